#!/usr/bin/env bash
# JUnit check: the JUnit XML that `adaptmc gate --junit` and `adaptmc nightly` write is valid
# against the schema Jenkins' xUnit plugin checks reports with (scripts/junit/junit-10.xsd),
# read by the xmlschema package from PyPI in a virtual environment (target/junit-venv).
# Between them the files hold every verdict: PASS, FAIL and INCONCLUSIVE from a rules file of
# its own, SKIP from a first night without a baseline, a regression rule on the second, and
# ERROR from a third with a broken campaign file.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${ADAPTMC_JUNIT_VENV:-target/junit-venv}
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r scripts/junit/requirements.txt
# The binary `cargo test --release` builds, as scripts/check-interop.sh uses.
cargo test --release --no-run --quiet
adaptmc=target/release/adaptmc
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT

# gate exits 1 when a rule fails or is inconclusive; its JUnit file is written either way.
gate() { # OUT-FILE GATE-ARGS...
  local out=$1 code=0
  shift
  "$adaptmc" gate "$@" --junit "$out" > "$root/gate.log" || code=$?
  [ "$code" -le 1 ] || { cat "$root/gate.log" >&2; echo "adaptmc gate exited $code" >&2; exit 1; }
}

"$adaptmc" run campaigns/smoke.toml --samples 20 --out "$root/run" --quiet
"$adaptmc" run campaigns/smoke.toml --samples 20 --seed 7 --out "$root/baseline" --quiet
# The campaign's own rules, its regression rule against the second run.
gate "$root/gate-campaign.xml" "$root/run" --baseline "$root/baseline"
# 20 runs: the open-loop controller fails, 0 failures of 20 cannot show a rate below 5 % at
# 90 % (inconclusive), and can show one below 50 %; a quantile rule; markup in a name.
cat > "$root/rules.toml" <<'EOF'
[[gate]]
name = "open loop fails <often> & loudly"
controller = "none"
metric = "failure_rate"
max = 0.01
confidence = 0.9

[[gate]]
controller = "ocm-cov"
metric = "failure_rate"
max = 0.05
confidence = 0.9

[[gate]]
controller = "ocm-cov"
metric = "failure_rate"
max = 0.5
confidence = 0.9

[[gate]]
metric = "max_abs_theta_error_rad"
quantile = 0.5
max = 1.0
EOF
gate "$root/gate-rules.xml" "$root/run" --rules "$root/rules.toml"

# Two nights of a copy of the smoke campaign with 20 samples: the first has no baseline.
mkdir "$root/campaigns"
sed 's/^samples = .*/samples = 20/' campaigns/smoke.toml > "$root/campaigns/smoke.toml"
for date in 2026-01-01 2026-01-02; do
  code=0
  "$adaptmc" nightly --campaigns "$root/campaigns" --results "$root/results" --date "$date" \
    --junit "$root/nightly-$date.xml" --quiet > "$root/nightly.log" || code=$?
  [ "$code" -le 1 ] || { cat "$root/nightly.log" >&2; echo "adaptmc nightly exited $code" >&2; exit 1; }
done

# A third night with a campaign file that does not load: an ERROR test case, exit 2.
printf '[campaign]\nname = 1\n' > "$root/campaigns/broken.toml"
code=0
"$adaptmc" nightly --campaigns "$root/campaigns" --results "$root/results" --date 2026-01-03 \
  --junit "$root/nightly-2026-01-03.xml" --quiet > "$root/nightly.log" || code=$?
[ "$code" -eq 2 ] || { cat "$root/nightly.log" >&2; echo "nightly exited $code, not 2" >&2; exit 1; }

"$venv/bin/python" scripts/check-junit.py "$root"/gate-*.xml "$root"/nightly-*.xml
# Every verdict appeared somewhere, so every branch of the writer was validated.
for element in '<failure ' '<skipped ' '<system-out>' '<error '; do
  grep -q "$element" "$root"/*.xml || { echo "no $element in any JUnit file" >&2; exit 1; }
done
grep -q 'type="INCONCLUSIVE"' "$root"/*.xml || { echo "no INCONCLUSIVE verdict" >&2; exit 1; }
echo "junit check: all JUnit files valid"
