#!/usr/bin/env python3
"""Browser check of an `adaptmc report` HTML file, in a real headless Chromium over CDP.

The report is promised to be one self-contained file that a reader can open anywhere: no
network, no script errors, figures that are drawn and named for screen readers, readable on a
phone and on paper. This script opens it in Chromium through the DevTools protocol and checks:

1. No request but the document itself: every other Network.requestWillBeSent (an image, a
   font, a style sheet, a data: URL: Chromium reports those too) and every WebSocket is named.
   So is every src, href (but <a>'s), srcset, poster and CSS url() in the page that points
   outside it, for what Chromium never requests: a lazy image, an image that does not decode.
2. No console message of level error or warning (console.assert counts as an error), no
   uncaught exception (Runtime.exceptionThrown), no Log.entryAdded of level error or warning
   (a failed load, a font that does not decode).
3. Every <figure> and every <svg> has a content box of non-zero width and height (a border
   alone is not a figure), every outermost <svg> has role="img" and an accessible name (a
   <title> child, aria-label, or aria-labelledby naming elements with text), and there are
   at least --min-figures figures: <figure> elements, and <svg> elements outside any <figure>.
4. On a 390 px wide phone the page lays out at 390 px (a viewport meta tag) and does not
   scroll sideways, and the figures keep a non-zero size; with print media too.
5. A full-page screenshot at 1200 px wide, for a person to look at.

Usage: report_browser.py REPORT.html --screenshot OUT.png [--min-figures N] [--timeout S]
Exit 0 when every check passes, 1 when one fails (or Chromium times out), 2 on bad usage.
Only the standard library and the websockets package (scripts/report-browser-requirements.txt).
"""

import argparse
import base64
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request

from websockets.sync.client import connect

CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
DESKTOP = {"width": 1200, "height": 800, "deviceScaleFactor": 1, "mobile": False}
PHONE = {"width": 390, "height": 844, "deviceScaleFactor": 1, "mobile": True}


class CheckTimeout(Exception):
    """Chromium did not answer in time."""


# The sizes and names of the figures, measured in the page. Returns a JSON string.
MEASURE_FIGURES_JS = r"""
(() => {
  const describe = (el) => {
    let s = el.tagName.toLowerCase();
    if (el.id) s += '#' + el.id;
    const fig = el.closest('figure');
    if (fig && fig !== el && fig.id) s += ' in figure#' + fig.id;
    const caption = fig && fig.querySelector('figcaption');
    if (caption) s += ' ("' + caption.textContent.trim().slice(0, 50) + '")';
    return s;
  };
  const text = (el) => (el ? el.textContent.trim() : '');
  const accessibleName = (svg) => {
    const label = (svg.getAttribute('aria-label') || '').trim();
    if (label) return label;
    const ids = (svg.getAttribute('aria-labelledby') || '').split(/\s+/).filter(Boolean);
    const labelled = ids.map((id) => text(document.getElementById(id))).join(' ').trim();
    if (labelled) return labelled;
    const title = Array.from(svg.children).find((c) => c.tagName.toLowerCase() === 'title');
    return text(title);
  };
  // The content box: a border alone (a 0 x 0 svg with a 1 px border is 2 x 2) draws nothing.
  const contentSize = (el) => {
    const r = el.getBoundingClientRect();
    const s = getComputedStyle(el);
    const px = (names) => names.reduce((sum, n) => sum + (parseFloat(s.getPropertyValue(n)) || 0), 0);
    return [Math.max(0, r.width - px(['border-left-width', 'border-right-width', 'padding-left', 'padding-right'])),
            Math.max(0, r.height - px(['border-top-width', 'border-bottom-width', 'padding-top', 'padding-bottom']))];
  };
  const elements = Array.from(document.querySelectorAll('figure, svg'));
  const items = elements.map((el) => {
    const [width, height] = contentSize(el);
    const item = {what: describe(el), size: [], name: []};
    if (!(width > 0 && height > 0)) {
      item.size.push('drawn ' + Math.round(width) + ' x ' + Math.round(height) + ' px');
    }
    const outerSvg = el.tagName.toLowerCase() === 'svg' && !el.parentElement.closest('svg');
    if (outerSvg && el.getAttribute('role') !== 'img') {
      item.name.push('no role="img"');
    }
    if (outerSvg && !accessibleName(el)) {
      item.name.push('no accessible name (<title>, aria-label or aria-labelledby)');
    }
    return item;
  });
  const figures = document.querySelectorAll('figure').length +
    Array.from(document.querySelectorAll('svg'))
      .filter((s) => !s.closest('figure') && !s.parentElement.closest('svg')).length;
  return JSON.stringify({figures: figures, items: items});
})()
"""

# The page's layout width and what sticks out past it. On a phone (mobile emulation) Chromium
# zooms out to show a page that is too wide, so window.innerWidth grows to the content's width
# and scrollWidth <= innerWidth holds for every page: the layout viewport is the width of the
# root element, documentElement.clientWidth, which is 980 px on a page without a viewport tag.
MEASURE_WIDTH_JS = r"""
(() => {
  const layout = document.documentElement.clientWidth;
  const wide = [];
  for (const el of document.body.querySelectorAll('*')) {
    const right = el.getBoundingClientRect().right;
    if (right > layout + 1 && el.parentElement.getBoundingClientRect().right <= layout + 1) {
      wide.push(el.tagName.toLowerCase() + (el.id ? '#' + el.id : '') + ' reaches ' + Math.round(right) + ' px');
    }
  }
  return JSON.stringify({scrollWidth: document.documentElement.scrollWidth, layoutWidth: layout,
                         innerWidth: window.innerWidth, wide: wide.slice(0, 5)});
})()
"""

# Everything in the page that names a resource other than a #fragment of the page itself, a
# check beside the Network events: Chromium reports no request for an image that does not
# decode (seen with a truncated data: GIF) nor for a lazy image never scrolled to. Links (<a>)
# are navigation, not resources.
FIND_REFERENCES_JS = r"""
(() => {
  const found = [];
  const outside = (value) => value !== null && value.trim() !== '' && !value.trim().startsWith('#');
  const cssUrl = /url\(\s*['"]?(?!#)/;
  for (const el of document.querySelectorAll('*')) {
    const tag = el.tagName.toLowerCase();
    if (tag === 'a') continue;
    for (const name of ['src', 'srcset', 'href', 'xlink:href', 'poster'].concat(tag === 'object' ? ['data'] : [])) {
      const value = el.getAttribute(name);
      if (outside(value)) found.push(tag + ' ' + name + '="' + value.slice(0, 100) + '"');
    }
    const style = el.getAttribute('style') || '';
    if (cssUrl.test(style)) found.push(tag + ' style="' + style.slice(0, 100) + '"');
  }
  for (const sheet of document.styleSheets) {
    let rules = [];
    try { rules = sheet.cssRules; } catch (e) { /* another origin's sheet: its <link> is named */ }
    for (const rule of rules) {
      if (cssUrl.test(rule.cssText)) found.push('CSS rule ' + rule.cssText.slice(0, 100));
    }
  }
  return JSON.stringify(found);
})()
"""

# Two animation frames: a new viewport or media type has been laid out and painted.
SETTLE_JS = "new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))"


def exception_text(details):
    """The message and stack of a Runtime exceptionDetails."""
    return details.get("exception", {}).get("description") or details.get("text")


class Cdp:
    """One DevTools WebSocket: commands wait for their answer, events are kept in order."""

    def __init__(self, ws, deadline):
        self.ws = ws
        self.deadline = deadline
        self.next_id = 0
        self.events = []

    def remaining(self, waiting_for):
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise CheckTimeout(f"timed out waiting for {waiting_for}")
        return left

    def receive(self, waiting_for, timeout=None):
        wait = self.remaining(waiting_for)
        if timeout is not None:
            wait = min(wait, timeout)
        try:
            message = json.loads(self.ws.recv(timeout=wait))
        except TimeoutError:
            raise CheckTimeout(f"timed out waiting for {waiting_for}") from None
        if "method" in message:
            self.events.append(message)
        return message

    def send(self, method, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            message = self.receive(f"the answer to {method}")
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"{method} failed: {message['error']}")
                return message["result"]

    def wait_for_event(self, method):
        seen = len(self.events)
        while not any(e["method"] == method for e in self.events[seen:]):
            self.receive(method)

    def drain(self, seconds):
        """Keep the events that come in the next few seconds (late console messages)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                self.receive("events", timeout=end - time.monotonic())
            except CheckTimeout:
                return

    def evaluate(self, expression, await_promise=False):
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True,
                           awaitPromise=await_promise)
        if "exceptionDetails" in result:
            raise RuntimeError(f"evaluating in the page failed: {exception_text(result['exceptionDetails'])}")
        return result["result"].get("value")


def start_chromium(profile):
    """Chromium in its own process group, so that its helper processes end with it."""
    log = open(profile / "chromium-stderr.log", "wb")
    command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
               f"--user-data-dir={profile}", "--remote-debugging-port=0",
               "--no-first-run", "--no-default-browser-check", "--hide-scrollbars",
               "about:blank"]
    try:
        return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=log,
                                start_new_session=True)
    finally:
        log.close()


def stop_chromium(process):
    if process.poll() is not None:
        return
    os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=5)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def page_websocket(process, profile, deadline):
    """The WebSocket URL of Chromium's first tab, once DevToolsActivePort names the port."""
    port_file = profile / "DevToolsActivePort"
    while time.monotonic() < deadline:
        if process.poll() is not None:
            log = (profile / "chromium-stderr.log").read_text(errors="replace")
            raise RuntimeError(f"chromium exited with {process.returncode}:\n{log[-2000:]}")
        lines = port_file.read_text().split() if port_file.exists() else []
        if lines:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{lines[0]}/json/list",
                                            timeout=5) as answer:
                    pages = [t for t in json.load(answer) if t["type"] == "page"]
            except OSError:
                pages = []
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
        time.sleep(0.1)
    raise CheckTimeout("timed out waiting for chromium to open its DevTools port")


def load(cdp, url):
    for domain in ("Network", "Page", "Runtime", "Log"):
        cdp.send(f"{domain}.enable")
    cdp.send("Emulation.setDeviceMetricsOverride", **DESKTOP)
    navigation = cdp.send("Page.navigate", url=url)
    if navigation.get("errorText"):
        raise RuntimeError(f"navigating to {url} failed: {navigation['errorText']}")
    cdp.wait_for_event("Page.loadEventFired")
    cdp.drain(0.5)
    return navigation.get("loaderId")


def check_requests(events, url, loader_id):
    """Failures for every request but the document's own; and how many requests were seen."""
    requests = [e["params"] for e in events if e["method"] == "Network.requestWillBeSent"]
    others = [r for r in requests
              if not (r["requestId"] == loader_id and r["request"]["url"] == url)]
    failures = [f"network request: {r['request']['url'][:200]} ({r.get('type', '?')})"
                for r in others]
    failures += [f"WebSocket opened: {e['params']['url']}"
                 for e in events if e["method"] == "Network.webSocketCreated"]
    return failures, len(requests)


def check_references(cdp):
    found = json.loads(cdp.evaluate(FIND_REFERENCES_JS))
    return [f"refers to a resource outside the document: {what}" for what in found]


def console_text(params):
    parts = []
    for arg in params.get("args", []):
        parts.append(str(arg.get("value", arg.get("description", arg.get("type")))))
    return " ".join(parts)


def check_console(events):
    """Failures for console errors and warnings, exceptions and Log errors; messages seen."""
    failures, messages = [], 0
    for event in events:
        method, params = event["method"], event["params"]
        if method == "Runtime.consoleAPICalled":
            messages += 1
            if params["type"] in ("error", "warning", "assert"):
                failures.append(f"console.{params['type']}: {console_text(params)}")
        elif method == "Runtime.exceptionThrown":
            details = params["exceptionDetails"]
            failures.append(f"uncaught exception at line {details.get('lineNumber', 0) + 1}: "
                            f"{exception_text(details)}")
        elif method == "Log.entryAdded":
            messages += 1
            entry = params["entry"]
            if entry["level"] in ("error", "warning"):
                failures.append(f"log {entry['level']} ({entry.get('source')}): {entry['text']}")
    return failures, messages


def check_figures(cdp, where):
    """Failures for figures without size or name, and the number of figures."""
    measured = json.loads(cdp.evaluate(MEASURE_FIGURES_JS))
    failures = []
    for item in measured["items"]:
        failures += [f"{where}: {item['what']}: {problem}" for problem in item["size"]]
        failures += [f"{item['what']}: {problem}" for problem in item["name"]]
    return failures, measured["figures"]


def check_phone(cdp):
    cdp.send("Emulation.setDeviceMetricsOverride", **PHONE)
    cdp.evaluate(SETTLE_JS, await_promise=True)
    width = json.loads(cdp.evaluate(MEASURE_WIDTH_JS))
    failures = []
    if width["layoutWidth"] != PHONE["width"]:
        failures.append(f"phone: the page lays out {width['layoutWidth']} px wide on a "
                        f"{PHONE['width']} px phone (no <meta name=viewport "
                        f"content=\"width=device-width\">?)")
    elif width["scrollWidth"] > width["layoutWidth"] + 1:
        failures.append(f"phone: the page scrolls sideways, {width['scrollWidth']} px of content "
                        f"in {width['layoutWidth']} px (Chromium zooms out to "
                        f"{width['innerWidth']} px): " + ", ".join(width["wide"]))
    failures += check_figures(cdp, "phone")[0]
    return failures


def check_print(cdp):
    cdp.send("Emulation.setDeviceMetricsOverride", **DESKTOP)
    cdp.send("Emulation.setEmulatedMedia", media="print")
    cdp.evaluate(SETTLE_JS, await_promise=True)
    failures = check_figures(cdp, "print")[0]
    cdp.send("Emulation.setEmulatedMedia", media="")
    return failures


def screenshot(cdp, out):
    """The whole page at desktop width, not only the first screenful."""
    cdp.send("Emulation.setDeviceMetricsOverride", **DESKTOP)
    cdp.evaluate(SETTLE_JS, await_promise=True)
    size = cdp.send("Page.getLayoutMetrics")["cssContentSize"]
    clip = {"x": 0, "y": 0, "width": DESKTOP["width"], "height": size["height"], "scale": 1}
    shot = cdp.send("Page.captureScreenshot", format="png", captureBeyondViewport=True, clip=clip)
    out.write_bytes(base64.b64decode(shot["data"]))
    return int(size["height"])


def run_checks(cdp, url, args):
    loader_id = load(cdp, url)
    failures = check_references(cdp)
    figure_failures, figures = check_figures(cdp, "desktop")
    failures += figure_failures
    if figures < args.min_figures:
        failures.append(f"{figures} figures, fewer than --min-figures {args.min_figures}")
    failures += check_phone(cdp)
    failures += check_print(cdp)
    height = screenshot(cdp, args.screenshot)
    # Requests and messages last: they include any the resizing and print media set off.
    request_failures, requests = check_requests(cdp.events, url, loader_id)
    console_failures, messages = check_console(cdp.events)
    # One line for each problem, though fonts, say, fail again at each new viewport.
    failures = list(dict.fromkeys(request_failures + console_failures + failures))
    print(f"report browser check: {figures} figures checked (desktop, 390 px phone, print), "
          f"{requests} network request(s) seen (the document included), "
          f"{messages} console or log message(s); screenshot {args.screenshot} "
          f"({DESKTOP['width']} x {height} px)", flush=True)
    return failures


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", type=pathlib.Path)
    parser.add_argument("--screenshot", type=pathlib.Path, required=True)
    parser.add_argument("--min-figures", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=60.0,
                        help="seconds for the whole check (default 60)")
    args = parser.parse_args()
    if not args.report.is_file():
        parser.error(f"no such file: {args.report}")
    return args


def main():
    args = parse_args()
    # A killed check still stops Chromium and removes its profile (the finally below).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    url = args.report.resolve().as_uri()
    deadline = time.monotonic() + args.timeout
    profile = pathlib.Path(tempfile.mkdtemp(prefix="report-browser-"))
    process = None
    try:
        process = start_chromium(profile)
        ws_url = page_websocket(process, profile, deadline)
        with connect(ws_url, max_size=None, open_timeout=max(deadline - time.monotonic(), 1)) as ws:
            failures = run_checks(Cdp(ws, deadline), url, args)
    except CheckTimeout as e:
        failures = [f"{e} (after {args.timeout:g} s, --timeout)"]
    except Exception as e:
        failures = [f"{type(e).__name__}: {e}"]
    finally:
        if process:
            stop_chromium(process)
        shutil.rmtree(profile, ignore_errors=True)
    for failure in failures:
        print(f"FAIL {failure}", file=sys.stderr)
    if failures:
        print(f"report browser check failed: {len(failures)} problem(s) in {args.report}",
              file=sys.stderr)
        return 1
    print(f"report browser check passed: {args.report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
