#!/usr/bin/env bash
# Installs the HDF5 C library that the D4RL reader (hdf5-metno, feature `hdf5` of
# waymark-datasets) links. Debian/Ubuntu: libhdf5-dev. Elsewhere install HDF5 1.10+ with
# pkg-config metadata yourself, or build waymark-datasets with --no-default-features.
set -euo pipefail
if pkg-config --exists hdf5 2>/dev/null; then
    exit 0
fi
if command -v apt-get >/dev/null 2>&1; then
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then
        command -v sudo >/dev/null 2>&1 || { echo "error: installing libhdf5-dev needs root (or sudo)" >&2; exit 1; }
        SUDO="sudo"
    fi
    echo "installing libhdf5-dev (the HDF5 library for reading D4RL files)" >&2
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends libhdf5-dev pkg-config >/dev/null
    pkg-config --exists hdf5 && exit 0
fi
echo "error: the HDF5 library was not found; install libhdf5-dev (Debian/Ubuntu) or HDF5 >= 1.10 with pkg-config" >&2
exit 1
