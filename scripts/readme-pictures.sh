#!/usr/bin/env bash
# The README's pictures, made by the project's own commands: two of the paper's figures
# (`adaptmc figures`) and a screenshot of the top of a smoke run's report (`adaptmc report`,
# drawn by Debian's headless Chromium), into docs/.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
[ -x /usr/bin/chromium ] || { echo "needs /usr/bin/chromium (apt-get install chromium)" >&2; exit 2; }
# The binary `cargo test --release` builds, as the other scripts use.
cargo test --release --no-run --quiet
adaptmc=target/release/adaptmc
mkdir -p docs

"$adaptmc" figures --out "$root/figures" > /dev/null
cp "$root/figures/fig2-pitch-rate-mrac.png" "$root/figures/fig8-gain-ocm-cov-beta0.5.png" docs/

"$adaptmc" run campaigns/smoke.toml --out "$root/run" --quiet
code=0
"$adaptmc" gate "$root/run" > /dev/null || code=$?
[ "$code" -le 1 ] || { echo "adaptmc gate exited $code" >&2; exit 1; }
"$adaptmc" report "$root/run" --out "$root/report.html" > /dev/null
timeout 60 /usr/bin/chromium --headless --no-sandbox --disable-gpu \
  --user-data-dir="$root/profile" --hide-scrollbars --window-size=1000,1500 \
  --screenshot=docs/report.png "file://$root/report.html" 2> "$root/chromium.log" \
  || { tail -n 20 "$root/chromium.log" >&2; exit 1; }
ls -l docs/fig2-pitch-rate-mrac.png docs/fig8-gain-ocm-cov-beta0.5.png docs/report.png
