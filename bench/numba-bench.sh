#!/usr/bin/env bash
# The numba peer of adaptmc's benchmark: makes a virtual environment at ${VENV:-/tmp/numba-venv}
# when it is missing, installs bench/numba-requirements.txt into it, and runs
# bench/numba-bench.py with the arguments given (--runs, --threads, --repeat, --json, --check).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
venv=${VENV:-/tmp/numba-venv}
[ -x "$venv/bin/python" ] || "${PYTHON:-python3}" -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r "$here/numba-requirements.txt"
exec "$venv/bin/python" "$here/numba-bench.py" "$@"
