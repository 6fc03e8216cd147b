#!/usr/bin/env bash
# The virtual environment of the Python package's tests and benchmark, from PyPI:
# python/requirements-test.txt, installed again whenever that file changes. Prints the
# environment's directory. usage: setup-python.sh   (WAYMARK_PY_VENV overrides the place,
# default ~/.cache/waymark/py-venv)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv=${WAYMARK_PY_VENV:-$HOME/.cache/waymark/py-venv}
requirements="$root/python/requirements-test.txt"
stamp="$venv/.waymark-requirements"
command -v python3 >/dev/null || { echo "setup-python: python3 (3.9 or later, with venv and pip) is needed" >&2; exit 1; }
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$requirements" "$stamp"; then
  echo "setup-python: installing $requirements into $venv" >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --upgrade pip >&2
  "$venv/bin/pip" install --quiet -r "$requirements" >&2
  cp "$requirements" "$stamp"
fi
echo "$venv"
