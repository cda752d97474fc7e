#!/usr/bin/env bash
# Separate virtual environment with lerobot 0.4.4 for the optional `parity` tests: GR00T N1.5 numerical parity
# (tests/backbones/test_gr00t_parity.py) and lerobot reading dcvla's datasets (tests/data/test_lerobot_readback.py),
# and for `lerobot-train` on dcvla's datasets (docs/lerobot.md).
#
#   bash scripts/setup_parity_env.sh                          # venv at $HOME/.cache/dcvla/parity-venv
#   DCVLA_PARITY_VENV=/work/parity-venv bash scripts/setup_parity_env.sh
#   DCVLA_PARITY_VENV=/work/parity-venv .venv/bin/python -m pytest -m parity tests/backbones/test_gr00t_parity.py
#
# The reference is lerobot 0.4.4's vendored GR00T N1.5 code. lerobot 0.4.4 pins torch<2.11 and
# torchvision<0.26, so it cannot share the project's environment (torch 2.13 CPU, and torchvision must never be
# installed there: transformers imports it and breaks). This venv gets torch 2.9.1 + torchvision 0.24.1 (on
# x86_64 PyPI only has the CUDA build: several GB, it runs on the CPU), lerobot 0.4.4 WITHOUT its dependencies
# (its full set and its `groot` extra pull flash-attn, decord, rerun, wandb, ...), and then only the packages
# that importing `lerobot.policies.groot` and running `lerobot-train` need, inside lerobot's own version ranges. Nothing here imports
# dcvla, and nothing is installed into the project's environment.
#
# Idempotent: a second run finds the stamp for the same requirement list and installs nothing.
set -euo pipefail

venv="${DCVLA_PARITY_VENV:-$HOME/.cache/dcvla/parity-venv}"
python_bin="${DCVLA_PYTHON:-python3}"
repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

case "$(cd "$(dirname "$venv")" 2>/dev/null && pwd)/" in
    "$repo_root"/*) echo "[parity setup] put the venv outside the repository (got $venv)" >&2; exit 2 ;;
esac

torch_reqs=("torch==2.9.1" "torchvision==0.24.1")
# What `import lerobot.policies.groot.{groot_n1, action_head.*, eagle2_hg_model.*}` needs (found by importing):
# lerobot.policies/__init__ imports every policy config, which pulls draccus, datasets, accelerate, imageio,
# pyserial, deepdiff and av; the Eagle model imports peft; the DiT imports diffusers.
deps=(
    "transformers==4.57.6"
    "diffusers>=0.27.2,<0.36.0"
    "huggingface-hub>=0.34.2,<0.36.0"
    "safetensors>=0.4.3,<1.0.0"
    "einops>=0.8.0,<0.9.0"
    "draccus==0.10.0"
    "datasets>=4.0.0,<5.0.0"
    "accelerate>=1.10.0,<2.0.0"
    "imageio>=2.34.0,<3.0.0"
    "pyserial>=3.5,<4.0"
    "deepdiff>=7.0.1,<9.0.0"
    "av>=15.0.0,<16.0.0"
    "peft>=0.13.0,<1.0.0"
    # `lerobot-train` on dcvla's datasets (docs/training.md: lerobot's own policies on our benchmark)
    "termcolor>=2.4.0,<4.0.0"
    "gymnasium>=1.1.1,<2.0.0"
    # scripts/parity/peer_same_torch.py imports dcvla's backbone config beside lerobot's
    "pydantic>=2.7,<3.0"
)
lerobot_req="lerobot==0.4.4"

if [ ! -x "$venv/bin/python" ]; then
    echo "[parity setup] creating virtual environment at $venv"
    mkdir -p "$(dirname "$venv")"
    "$python_bin" -m venv "$venv"
fi
py="$venv/bin/python"
stamp="$venv/.dcvla-parity-stamp"
want="$(printf '%s\n' "${torch_reqs[@]}" "$lerobot_req" "${deps[@]}" | sha256sum | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    echo "[parity setup] $venv is up to date"
    exit 0
fi

pip=("$py" -m pip install --disable-pip-version-check --no-input -q)
echo "[parity setup] installing ${torch_reqs[*]} (several GB on x86_64)"
"${pip[@]}" "${torch_reqs[@]}"
echo "[parity setup] installing $lerobot_req without its dependencies"
"${pip[@]}" --no-deps "$lerobot_req"
echo "[parity setup] installing what lerobot.policies.groot imports"
"${pip[@]}" "${torch_reqs[@]}" "${deps[@]}"

"$py" - <<'PY'
import lerobot.policies.groot.action_head.flow_matching_action_head  # noqa: F401
import lerobot.policies.groot.eagle2_hg_model.modeling_eagle2_5_vl  # noqa: F401
import lerobot.policies.groot.groot_n1  # noqa: F401
import torch

print(f"[parity setup] lerobot GR00T N1.5 imports with torch {torch.__version__}")
PY
echo "$want" > "$stamp"
echo "[parity setup] done: DCVLA_PARITY_VENV=$venv .venv/bin/python -m pytest -m parity tests/backbones/test_gr00t_parity.py"
