#!/usr/bin/env bash
# What recipes/render.py needs beyond the package's own extras, on a machine without a screen:
#
# - a GL library MuJoCo draws offscreen with (MUJOCO_GL=egl or MUJOCO_GL=osmesa; render.py
#   takes the first that opens a context), from Debian's (or Ubuntu's) packages:
#     libegl1          the EGL loader (libglvnd)
#     libegl-mesa0     Mesa's EGL, which renders without a display (surfaceless)
#     libgl1-mesa-dri  Mesa's software rasteriser (llvmpipe): EGL's renderer on a CPU
#     libosmesa6       OSMesa, the fallback where EGL finds no device
# - imageio and imageio-ffmpeg (its wheel ships an ffmpeg binary) for .mp4 files; GIFs need
#   only Pillow, which matplotlib (the recipes extra) already installs.
#
# The Python packages (the package's render extra) go to the interpreter named by PYTHON
# (default: python3), e.g.
#   PYTHON=.venv/bin/python bash recipes/render_setup.sh
# Without apt-get the GL part is left to the system's package manager (macOS draws with CGL:
# nothing to install).
set -euo pipefail

PYTHON="${PYTHON:-python3}"
GL_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6)

if command -v apt-get >/dev/null 2>&1; then
    sudo=""
    if [ "$(id -u)" -ne 0 ]; then
        sudo="sudo"
    fi
    $sudo apt-get update -q
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${GL_PACKAGES[@]}"
else
    echo "render_setup.sh: no apt-get here; install EGL (Mesa) or OSMesa with the system's package manager: ${GL_PACKAGES[*]}" >&2
fi

# the package's render extra (pyproject.toml): imageio and imageio-ffmpeg
"$PYTHON" -m pip install -q -e "$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)[render]"
