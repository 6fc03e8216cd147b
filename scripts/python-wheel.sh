#!/usr/bin/env bash
# Builds the Python package's wheel: maturin (release, abi3 for CPython >= 3.9), then PyPA's
# auditwheel gives it the most compatible manylinux tag this machine's glibc allows, leaving
# out libmujoco.so.3.17.0, which the `mujoco==3.17.0` wheel provides (the extension's rpath
# finds it there). Prints the wheel's path. usage: python-wheel.sh [OUT_DIR]  (default
# target/wheels)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="$(realpath -m "${1:-$root/target/wheels}")"
venv="$("$root/scripts/setup-python.sh")"
export PATH="$venv/bin:$PATH"
rm -rf "$out/linux" && mkdir -p "$out"
maturin build --quiet --release -m "$root/python/Cargo.toml" --compatibility linux --out "$out/linux" >&2
raw=("$out"/linux/waymark-*.whl)
auditwheel repair --exclude libmujoco.so.3.17.0 -w "$out" "${raw[0]}" >&2
name="$(basename "${raw[0]}")"
ls -t "$out"/"${name%%-linux_*}"-*manylinux*.whl | head -1
