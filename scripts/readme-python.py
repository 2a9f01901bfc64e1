"""The README's Python examples, run as a reader would: each ```python block of README.md runs in
a directory holding a fresh run of the smoke campaign (results/smoke/latest), and when a ```text
block follows it, what it prints must be that text.

Usage: readme-python.py README DIR, with DIR the directory to run them in."""

import pathlib
import subprocess
import sys


def blocks(markdown):
    """The fenced code blocks of a Markdown text: (line, info, text), in order."""
    found, open_block = [], None
    for number, line in enumerate(markdown.splitlines(), 1):
        if line.lstrip().startswith("```"):
            if open_block is None:
                open_block = (number, line.strip()[3:].strip(), [])
            else:
                found.append((open_block[0], open_block[1], "\n".join(open_block[2]) + "\n"))
                open_block = None
        elif open_block is not None:
            open_block[2].append(line)
    return found


def main():
    readme, where = pathlib.Path(sys.argv[1]), sys.argv[2]
    found = blocks(readme.read_text())
    ran = bad = 0
    for i, (line, info, text) in enumerate(found):
        if info != "python":
            continue
        out = subprocess.run([sys.executable, "-c", text], cwd=where, capture_output=True, text=True)
        ran += 1
        if out.returncode != 0:
            print(f"{readme}:{line}: the example fails:\n{out.stderr}", file=sys.stderr)
            bad += 1
            continue
        shown = found[i + 1] if i + 1 < len(found) and found[i + 1][1] == "text" else None
        if shown and out.stdout.rstrip() != shown[2].rstrip():
            print(f"{readme}:{line}: the README shows\n{shown[2]}but it printed\n{out.stdout}", file=sys.stderr)
            bad += 1
    if ran < 2:
        print(f"{readme}: only {ran} Python examples found", file=sys.stderr)
        bad += 1
    print(f"readme-python: {ran} examples run, {bad} wrong")
    sys.exit(1 if bad else 0)


main()
