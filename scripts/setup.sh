#!/usr/bin/env bash
# One-command setup: creates (or reuses) a virtual environment, installs torch first, then dcvla.
#
#   bash scripts/setup.sh                 # .venv in the repo, CPU torch 2.13.0, extras "dev"
#   DCVLA_VENV=/path/to/venv bash scripts/setup.sh
#   DCVLA_TORCH="torch==2.13.0" DCVLA_TORCH_INDEX_URL=https://download.pytorch.org/whl/cu128 bash scripts/setup.sh
#   DCVLA_EXTRAS="dev" bash scripts/setup.sh  # without the simulator (no robosuite / MuJoCo)
#
# Extras: "dev" (tests, ruff, and the MCAP tools of "mcap"), "mcap" (dcvla data import-mcap / export-mcap)
# and "sim" (robosuite + MuJoCo for the tabletop benchmark; robosuite itself is installed with --no-deps,
# see pyproject.toml). With "sim", missing Debian GL libraries for offscreen rendering (EGL, else OSMesa)
# are installed with apt-get when this runs as root; see docs/install.md.
#
# Idempotent: a second run reuses the environment and installs nothing that is already satisfied.
set -euo pipefail

repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${DCVLA_VENV:-$repo_root/.venv}"
torch_spec="${DCVLA_TORCH:-torch==2.13.0}"
extras="${DCVLA_EXTRAS:-dev,sim}"
robosuite_spec="robosuite==1.5.2"
python_bin="${DCVLA_PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    echo "[dcvla setup] creating virtual environment at $venv"
    "$python_bin" -m venv "$venv"
fi
py="$venv/bin/python"
"$py" - <<'PY' || { echo "[dcvla setup] Python >= 3.11 is required" >&2; exit 2; }
import sys
sys.exit(0 if sys.version_info >= (3, 11) else 1)
PY

pip_quiet=(--disable-pip-version-check --no-input -q)
if ! "$py" -c "import torch" >/dev/null 2>&1; then
    echo "[dcvla setup] installing $torch_spec first (a plain 'torch' requirement could pull a multi-GB CUDA build)"
    if [ -n "${DCVLA_TORCH_INDEX_URL:-}" ]; then
        "$py" -m pip install "${pip_quiet[@]}" "$torch_spec" --index-url "$DCVLA_TORCH_INDEX_URL"
    else
        "$py" -m pip install "${pip_quiet[@]}" "$torch_spec"
    fi
fi

# Editable install of the project and its extras; pip skips what is already satisfied.
stamp="$venv/.dcvla-setup-stamp"
want="$(cat "$repo_root/pyproject.toml" | "$py" -c 'import hashlib,sys; print(hashlib.sha256(sys.stdin.buffer.read()).hexdigest())')-$extras"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! "$py" -c "import framework" >/dev/null 2>&1; then
    echo "[dcvla setup] installing dcvla[$extras] (editable)"
    spec="$repo_root"
    [ -n "$extras" ] && spec="$repo_root[$extras]"
    "$py" -m pip install "${pip_quiet[@]}" -e "$spec"
    echo "$want" > "$stamp"
fi

if [[ ",$extras," == *",sim,"* ]]; then
    if ! "$py" -c "import importlib.metadata as m, sys; sys.exit(m.version('robosuite') != '${robosuite_spec#*==}')" >/dev/null 2>&1; then
        echo "[dcvla setup] installing $robosuite_spec (--no-deps: its runtime dependencies come with the sim extra)"
        "$py" -m pip install "${pip_quiet[@]}" --no-deps "$robosuite_spec"
    fi
    # Offscreen rendering needs EGL (Mesa's llvmpipe on a CPU machine) or OSMesa.
    if ! ldconfig -p 2>/dev/null | grep -q "libEGL.so.1" && ! ldconfig -p 2>/dev/null | grep -q "libOSMesa"; then
        if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
            echo "[dcvla setup] installing the GL libraries MuJoCo renders with (libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6)"
            DEBIAN_FRONTEND=noninteractive apt-get install -y -q libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6 >/dev/null
        else
            echo "[dcvla setup] warning: neither libEGL nor libOSMesa was found; install them to render the tabletop benchmark" >&2
            echo "[dcvla setup]          (Debian/Ubuntu: sudo apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6)" >&2
        fi
    fi
fi

if "$py" -c "import torchvision" >/dev/null 2>&1; then
    echo "[dcvla setup] warning: torchvision is installed in $venv; with CPU torch 2.13 it breaks transformers." >&2
fi
echo "[dcvla setup] ready: $("$py" -c 'import torch, transformers; print(f"torch {torch.__version__}, transformers {transformers.__version__}")')"
