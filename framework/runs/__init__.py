"""Grids of runs: plan, train + evaluate each run, local process pool or SLURM arrays (``dcvla run``)."""
