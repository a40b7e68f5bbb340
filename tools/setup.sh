#!/usr/bin/env bash
# Set up volexplore on a fresh Debian/Ubuntu machine with Python >= 3.10:
# the system libraries Open3D needs at import, a virtual environment in .venv,
# and the package with its test dependencies.  Safe to run again: it only
# reinstalls when pyproject.toml has changed.
set -euo pipefail
cd "$(dirname "$0")/.."

as_root() { [ "$(id -u)" = 0 ]; }

apt_install() {  # apt_install PACKAGE... : install with apt as root, else say how
    if as_root && command -v apt-get >/dev/null; then
        echo "setup: installing $* with apt-get" >&2
        apt-get update -qq >/dev/null
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
    else
        echo "setup: missing system packages: $*" >&2
        echo "setup: install them with:  sudo apt-get install -y $*" >&2
        exit 1
    fi
}

# Open3D loads libusb-1.0 and libGL at import time (ImportError otherwise).
missing=()
ldconfig -p | grep -q 'libusb-1.0.so.0' || missing+=(libusb-1.0-0)
ldconfig -p | grep -q 'libGL.so.1' || missing+=(libgl1)
[ ${#missing[@]} -eq 0 ] || apt_install "${missing[@]}"

PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' 2>/dev/null; then
    echo "setup: volexplore needs Python >= 3.10 as '$PYTHON' (set PYTHON=/path/to/python3)" >&2
    exit 1
fi
if [ ! -x .venv/bin/python ]; then
    if ! "$PYTHON" -m venv .venv 2>/dev/null; then
        rm -rf .venv
        ver=$("$PYTHON" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
        apt_install "python${ver}-venv"
        "$PYTHON" -m venv .venv
    fi
fi

stamp=.venv/.volexplore-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "setup: installing volexplore and its dependencies into .venv (first run takes a few minutes)" >&2
    .venv/bin/python -m pip install -q --upgrade pip >/dev/null
    .venv/bin/python -m pip install -q -e ".[test]"
    echo "$want" > "$stamp"
fi

# Compile the numba kernels into their cache now, two halves at once, instead of in the
# first command (a few seconds when the cache is already warm).
.venv/bin/python tools/warmup.py
