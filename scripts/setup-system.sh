#!/usr/bin/env bash
# Installs the system packages the build and the tests use, from Debian's archive when they are
# missing (one `apt-get update` for all of them):
# - libhdf5-dev: the HDF5 C library that the D4RL reader (hdf5-metno, feature `hdf5` of
#   waymark-datasets) links. Elsewhere install HDF5 1.10+ with pkg-config metadata yourself, or
#   build waymark-datasets with --no-default-features.
# - chromium: the real browser the report's test opens `report.html` in (headless).
# - Mesa's EGL (libegl1, libegl-mesa0, libgl1-mesa-dri): the display-less OpenGL that MuJoCo's
#   offscreen renderer draws the Python envs' `rgb_array` frames with.
# - python3-venv: the Python package's tests run in a virtual environment (setup-python.sh).
# - xvfb, xauth, libvulkan1 and Mesa's Vulkan drivers (lavapipe, a CPU Vulkan): the rerun viewer
#   that the recordings' test opens to screenshot each kind of recording runs on a virtual X
#   display (scripts/viewer-test.sh); its OpenGL backend lacks a texture format it needs, Vulkan
#   on lavapipe draws everything.
set -euo pipefail
missing=()
pkg-config --exists hdf5 2>/dev/null || missing+=(libhdf5-dev pkg-config)
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
ldconfig -p | grep -q 'libEGL_mesa\.so\.0' || missing+=(libegl1 libegl-mesa0 libgl1-mesa-dri)
python3 -c 'import ensurepip, venv' 2>/dev/null || missing+=(python3-venv)
command -v xvfb-run >/dev/null 2>&1 && command -v xauth >/dev/null 2>&1 || missing+=(xvfb xauth)
ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1 && ldconfig -p | grep -q 'libvulkan\.so\.1' \
    || missing+=(libvulkan1 mesa-vulkan-drivers)
[ ${#missing[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
    echo "error: missing ${missing[*]}: install HDF5 >= 1.10 with pkg-config and Chromium yourself" >&2
    exit 1
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null 2>&1 || { echo "error: installing ${missing[*]} needs root (or sudo)" >&2; exit 1; }
    SUDO="sudo"
fi
echo "installing ${missing[*]} (Debian packages)" >&2
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
pkg-config --exists hdf5 || { echo "error: libhdf5-dev installed but pkg-config finds no hdf5" >&2; exit 1; }
command -v chromium >/dev/null || { echo "error: chromium installed but not on PATH" >&2; exit 1; }
