#!/usr/bin/env bash
# Idempotent set-up on a fresh machine: Debian GL packages for headless MuJoCo, a venv, the package.
# Sourced by run_default.sh and run_tests.sh; leaves the venv activated.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

GL_PACKAGES="libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libopengl0 libgl1 libosmesa6"
missing=$(for p in $GL_PACKAGES; do dpkg -s "$p" >/dev/null 2>&1 || echo "$p"; done)
if [ -n "$missing" ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
fi

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
[ -d .venv ] || "$PYTHON" -m venv .venv
# shellcheck disable=SC1091
. .venv/bin/activate
# The editable install is redone only when pyproject.toml changed since the last one (its hash is
# kept in the venv): a fresh clone installs, a second run starts at once.
# distributed: Ray, for the RayCollector tests
STAMP=.venv/.torchrl_raps-pyproject.sha256
if ! sha256sum --status -c "$STAMP" 2>/dev/null; then
  python -m pip install -q --upgrade pip
  python -m pip install -q -e ".[test,distributed]"
  sha256sum pyproject.toml > "$STAMP"
fi

export MUJOCO_GL=${MUJOCO_GL:-egl}
export PYOPENGL_PLATFORM=${PYOPENGL_PLATFORM:-$MUJOCO_GL}
