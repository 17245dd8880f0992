#!/usr/bin/env bash
# Make the Python venv for tools/gym: gym-duckietown with the pins that work headless on
# Debian 12 / CPython 3.11 (see tools/gym/README.md).
#   tools/gym/setup.sh [VENV]      (default tools/gym/.venv)
# Idempotent: a venv that already has the pinned packages is left as it is.
# Needs: python3 with the venv module (Debian: apt-get install python3-venv) and Mesa's EGL
# (libegl-mesa0, libgl1-mesa-dri, libglu1-mesa, libgbm1) for the headless renderer.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${1:-$here/.venv}"
start=$(date +%s)

# The pins (why: README.md "Setup"): pyglet 2.x has no GLU (gluNewQuadric import fails);
# numpy >= 1.24 (and 2.x) turn duckietown_world's ragged array into a ValueError in env.step.
pins=("duckietown-gym-daffy==6.1.34" "pyglet==1.5.27" "gym==0.26.2" "numpy==1.23.5")

have_pins() {
    [ -x "$venv/bin/python" ] || return 1
    "$venv/bin/python" - "${pins[@]}" <<'PY' 2>/dev/null
import sys
from importlib.metadata import version, PackageNotFoundError
for pin in sys.argv[1:]:
    name, want = pin.split("==")
    try:
        if version(name) != want:
            sys.exit(1)
    except PackageNotFoundError:
        sys.exit(1)
PY
}

if have_pins; then
    echo "setup.sh: $venv already has ${pins[*]} ($(( $(date +%s) - start )) s)"
    exit 0
fi

python="${PYTHON:-python3}"
if ! "$python" -c 'import sys; assert sys.version_info >= (3, 8)' 2>/dev/null; then
    echo "setup.sh: need python3 >= 3.8 (tested with 3.11); set PYTHON=..." >&2
    exit 2
fi
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv" || {
        echo "setup.sh: 'python3 -m venv' failed; on Debian: sudo apt-get install python3-venv" >&2
        exit 2
    }
fi
"$venv/bin/pip" install --upgrade pip
"$venv/bin/pip" install "${pins[@]}"
have_pins || { echo "setup.sh: the pins did not install" >&2; exit 1; }
"$venv/bin/python" -c 'import gym_duckietown.simulator' >/dev/null 2>&1 || {
    echo "setup.sh: gym_duckietown does not import; headless rendering needs Mesa's EGL:" >&2
    echo "  sudo apt-get install libegl-mesa0 libgl1-mesa-dri libglu1-mesa libgbm1" >&2
    exit 1
}
echo "setup.sh: made $venv in $(( $(date +%s) - start )) s"
