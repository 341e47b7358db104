#!/usr/bin/env bash
# Creates .venv and installs dearllava with its dependencies. Idempotent: a second run only checks.
#
# torch: where no NVIDIA GPU is visible we install the CPU build (torch==2.13.0; on this project's
# machines it is served from local disk). Set TORCH_INDEX_URL to pick a wheel index yourself, e.g. the
# PyTorch CPU or CUDA index for your platform. With a GPU, the default PyPI torch (a CUDA build) is used.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
PYTHON="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating virtual environment $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"
stamp="$VENV/.dearllava-installed"

# The console's browser test drives the system Chromium (Playwright downloads no browser). Install
# Debian's `chromium` where it is missing and apt can (root, or sudo without a password); otherwise
# say so and go on: that test then skips with the reason.
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1; then
    SUDO=""
    if [ "$(id -u)" != "0" ]; then
      if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then SUDO="sudo -n"; else SUDO="none"; fi
    fi
    if [ "$SUDO" != "none" ]; then
      echo "[setup] installing chromium (apt) for the console's browser test"
      { $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium; } \
        >/dev/null 2>&1 || echo "[setup] could not install chromium with apt: the browser test will skip"
    else
      echo "[setup] chromium missing and apt needs root: the console's browser test will skip"
    fi
  else
    echo "[setup] chromium missing and no apt: the console's browser test will skip"
  fi
fi

if [ -f "$stamp" ] && [ "$stamp" -nt pyproject.toml ] && "$PY" -c "import dearllava, torch" 2>/dev/null; then
  exit 0
fi

"$PY" -m pip install -q --upgrade pip

if ! "$PY" -c "import torch" 2>/dev/null; then
  extra=()
  if [ -n "${TORCH_INDEX_URL:-}" ]; then extra=(--index-url "$TORCH_INDEX_URL"); fi
  if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then
    echo "[setup] NVIDIA GPU found: installing a CUDA build of torch"
    "$PY" -m pip install -q "${extra[@]}" "torch>=2.4"
  else
    echo "[setup] no GPU found: installing the CPU build torch==2.13.0"
    "$PY" -m pip install -q "${extra[@]}" "torch==2.13.0"
  fi
fi

echo "[setup] installing dearllava and its dependencies"
"$PY" -m pip install -q -e ".[dev]"

touch "$stamp"
echo "[setup] done: $VENV"
