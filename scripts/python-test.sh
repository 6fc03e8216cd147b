#!/usr/bin/env bash
# The Python package's tests, from a real Python process: builds the manylinux wheel
# (scripts/python-wheel.sh), installs it into the test environment (scripts/setup-python.sh),
# then runs python/tests with pytest. BINARY is the `waymark` CLI the replay test compares against.
# usage: python-test.sh BINARY [pytest args...]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
binary="$(realpath "${1:?usage: python-test.sh BINARY [pytest args...]}")"
shift
venv="$("$root/scripts/setup-python.sh")"
export PATH="$venv/bin:$PATH"
start=$(date +%s)
wheel="$("$root/scripts/python-wheel.sh")"
pip install --quiet --force-reinstall --no-deps "$wheel"
echo "python-test: built and installed $(basename "$wheel") in $(( $(date +%s) - start )) s" >&2
# Outside the checkout, so `import waymark` finds the installed package, not python/waymark.
cd "$(mktemp -d)"
WAYMARK_BIN="$binary" exec python -m pytest -q -p no:cacheprovider "$root/python/tests" "$@"
