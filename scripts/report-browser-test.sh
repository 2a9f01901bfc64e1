#!/usr/bin/env bash
# Browser check: the HTML file `adaptmc report` writes is self-contained and works in a real
# browser, Debian's headless Chromium. scripts/report_browser.py drives it over the DevTools
# protocol (the websockets package from PyPI, in a virtual environment, target/browser-venv):
# no request but the document, no console error or warning, figures drawn and named at desktop
# width, on a phone and in print, and a full-page screenshot for a person to look at
# (target/report-screenshot.png). A second, plain Chromium run with its console on stderr
# checks the same page without the protocol, so the console check does not rest on the Python alone.
#
# REPORT_HTML=FILE checks that file instead of a report of a fresh smoke run;
# REPORT_SCREENSHOT=FILE and ADAPTMC_BROWSER_VENV=DIR move the screenshot and the venv;
# REPORT_MIN_FIGURES=N is the fewest figures the report may have (default: the 11 of the smoke
# report, or 1 for REPORT_HTML).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT

# Chromium is not installed on a fresh machine; Debian's package brings /usr/bin/chromium.
if [ ! -x /usr/bin/chromium ]; then
  { apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium; } \
    > "$root/apt.log" 2>&1 || { cat "$root/apt.log" >&2; echo "installing chromium failed" >&2; exit 1; }
fi
venv=${ADAPTMC_BROWSER_VENV:-target/browser-venv}
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r scripts/report-browser-requirements.txt

if [ -n "${REPORT_HTML:-}" ]; then
  report=$REPORT_HTML
  [ -f "$report" ] || { echo "REPORT_HTML: no such file: $report" >&2; exit 2; }
else
  # The binary `cargo test --release` builds, as scripts/check-interop.sh uses.
  cargo test --release --no-run --quiet
  adaptmc=target/release/adaptmc
  "$adaptmc" run campaigns/smoke.toml --samples 20 --out "$root/run" --quiet
  # Gated, so that the report shows verdicts too (gate exits 1 when a rule is inconclusive).
  code=0
  "$adaptmc" gate "$root/run" > "$root/gate.log" || code=$?
  [ "$code" -le 1 ] || { cat "$root/gate.log" >&2; echo "adaptmc gate exited $code" >&2; exit 1; }
  "$adaptmc" report "$root/run" --out "$root/report.html"
  report=$root/report.html
  # Failure rates, the tracking error's distribution, six robustness maps, three worst runs.
  min_figures=11
fi
screenshot=${REPORT_SCREENSHOT:-target/report-screenshot.png}
mkdir -p "$(dirname "$screenshot")"

# Both checks run, so one failing report shows what each of them saw.
status=0
"$venv/bin/python" scripts/report_browser.py "$report" --screenshot "$screenshot" \
  --min-figures "${REPORT_MIN_FIGURES:-${min_figures:-1}}" || status=1

# The plain run: with logging on stderr every console message and uncaught error is an
# INFO:CONSOLE line (the rest of stderr, D-Bus and GPU warnings, is Chromium's own). `timeout`
# because a page that never finishes loading would keep --dump-dom waiting for ever.
url=$("$venv/bin/python" -c 'import pathlib, sys; print(pathlib.Path(sys.argv[1]).resolve().as_uri())' "$report")
code=0
timeout 60 /usr/bin/chromium --headless --no-sandbox --disable-gpu --user-data-dir="$root/profile" \
  --enable-logging=stderr --v=0 --dump-dom "$url" > "$root/dom.html" 2> "$root/chromium.log" || code=$?
if [ "$code" -ne 0 ]; then
  tail -n 20 "$root/chromium.log" >&2
  echo "FAIL plain chromium --dump-dom exited $code (124: still loading after 60 s)" >&2
  status=1
elif grep 'INFO:CONSOLE' "$root/chromium.log" >&2; then
  echo "FAIL plain chromium run: the console lines above" >&2
  status=1
elif ! grep -q '<svg' "$root/dom.html"; then
  echo "FAIL plain chromium run: no <svg in the DOM it dumped" >&2
  status=1
else
  echo "plain chromium run: no console message, $(grep -o '<svg' "$root/dom.html" | wc -l) <svg in the DOM"
fi

[ "$status" -eq 0 ] || { echo "report browser test failed: $report" >&2; exit 1; }
echo "report browser test passed: $report (screenshot $screenshot)"
