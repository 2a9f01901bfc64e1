#!/usr/bin/env bash
# What the CI checks need besides Rust, fetched while the Rust build runs (.ci/run starts this
# in the background): Debian's chromium (the report's browser test), slurm-wlm and munge (the
# one-node Slurm cluster), and the Python virtual environments of the interop, JUnit and
# browser checks with their packages from PyPI. Each check installs what it needs itself when
# it is missing, so this only saves time; it is safe to run twice.
#
#     bash scripts/ci-prepare.sh          # from the repository root, as root for apt-get
set -euo pipefail
cd "$(dirname "$0")/.."
missing=()
[ -x /usr/bin/chromium ] || missing+=(chromium)
command -v slurmctld >/dev/null || missing+=(slurm-wlm)
command -v munged >/dev/null || missing+=(munge)
if [ ${#missing[@]} -gt 0 ] && [ "$(id -u)" = 0 ]; then
    apt-get update -q
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}"
fi
venv() { # DIR REQUIREMENTS
    [ -x "$1/bin/python" ] || python3 -m venv "$1"
    "$1/bin/pip" install --quiet --disable-pip-version-check -r "$2"
}
venv target/interop-venv scripts/interop-requirements.txt
venv target/junit-venv scripts/junit/requirements.txt
venv target/browser-venv scripts/report-browser-requirements.txt
