"""Performance benches: ``dcvla bench train|infer|data|eval|serve`` and the GPU check (scripts/gpu_check.sh).

Each bench measures its variants side by side in one process and reports ratios (bf16 over fp32, a method
over ``no_demo``, loader over consumption), so that a noisy shared machine still gives comparable figures.
See ``docs/performance.md``.
"""
