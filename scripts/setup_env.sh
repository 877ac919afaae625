#!/usr/bin/env bash
# Sets up everything the toolkit needs on a fresh Debian-like machine, idempotently:
#   - the system packages headless MuJoCo rendering needs (EGL on Mesa),
#   - a Python 3.12 interpreter (PATH, then pyenv, then uv-managed),
#   - a virtual environment in .venv/ at the repository root with the toolkit installed (editable).
# Re-running it is cheap: each step is skipped when already done.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

log() { printf '[setup] %s\n' "$*"; }

# 1. System packages for headless rendering (MUJOCO_GL=egl), the chromium the dashboard's browser
#    tests drive through Playwright, and the compiler that builds the Manus glove bridge (bridges/manus).
SYS_PKGS=(libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libusb-1.0-0 chromium cmake g++)
missing=()
for p in "${SYS_PKGS[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  log "installing system packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi

# 2. A Python 3.12.
find_python312() {
  local c
  for c in python3.12 "$(command -v pyenv >/dev/null 2>&1 && pyenv root)/versions/3.12"*/bin/python3.12; do
    if [ -n "$c" ] && command -v "$c" >/dev/null 2>&1 && \
       "$c" -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then
      command -v "$c"; return 0
    fi
  done
  return 1
}
if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then
  PY="$(find_python312 || true)"
  if [ -z "$PY" ]; then
    log "no Python 3.12 found; installing one with uv (from PyPI)"
    python3 -m pip install -q --user uv
    python3 -m uv python install 3.12
    PY="$(python3 -m uv python find 3.12)"
  fi
  log "creating .venv with $PY"
  rm -rf .venv
  "$PY" -m venv .venv
fi

# 3. The toolkit and its pinned dependencies (pyproject.toml says why each pin exists).
stamp=.venv/.lima-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  log "installing lima-toolkit and dependencies into .venv (first time: a few minutes, torch is ~3 GB)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[dev]"
  touch "$stamp"
fi
log "environment ready: $ROOT/.venv"
