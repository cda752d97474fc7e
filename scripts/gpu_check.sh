#!/usr/bin/env bash
# One-H100 check of SeeTraceAct at the official size (n1.5 backbone, V-JEPA 2 ViT-L demo encoder, random
# weights, bf16): chunk latency with the demo cached (VLM and action-expert parts, CUDA events) against
# GR00T N1.5's 47.88 ms, and training samples/s + memory at batch 32. A few minutes on one H100.
#
#   scripts/gpu_check.sh                       # writes outputs/gpu_check.json
#   scripts/gpu_check.sh --dry-run --out /tmp/gpu_check.json   # same code, CPU, tiny sizes (< 1 min)
#
# Interpreter: $DCVLA_PYTHON, else .venv/bin/python, else python3.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${DCVLA_PYTHON:-.venv/bin/python}"
[ -x "$PY" ] || PY=python3
exec "$PY" -m framework.perf.gpu_check "$@"
