"""Plots of a run's metrics log (written next to it as ``metrics.png``)."""

from __future__ import annotations

import json
from pathlib import Path

from framework.rundir.layout import METRICS_FILE

PLOT_FILE = "metrics.png"


def plot_metrics(run_dir: Path, out: Path | None = None) -> Path | None:
    """Plot every ``loss*`` term and the learning rate of ``run_dir/metrics.jsonl`` against the step.

    Args:
        run_dir: A run directory with ``metrics.jsonl``.
        out: Image path (default ``run_dir/metrics.png``); written atomically.

    Returns:
        The image path, or None when there is nothing to plot yet.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(run_dir) / METRICS_FILE
    records = [json.loads(line) for line in path.read_text().splitlines() if line] if path.is_file() else []
    if not records:
        return None
    steps = [r["step"] for r in records]
    loss_keys = sorted(
        {k for r in records for k in r if k.startswith("loss")}, key=lambda k: (k != "loss", k)
    )
    fig, (ax_loss, ax_lr) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, height_ratios=[3, 1])
    for key in loss_keys:
        ax_loss.plot(
            steps, [r.get(key, float("nan")) for r in records], label=key, lw=1.8 if key == "loss" else 1
        )
    ax_loss.set_yscale("log")
    ax_loss.set_ylabel("loss")
    ax_loss.legend(fontsize=8)
    ax_loss.grid(alpha=0.3)
    ax_loss.set_title(Path(run_dir).name)
    ax_lr.plot(steps, [r["lr"] for r in records], color="tab:gray")
    ax_lr.set_ylabel("lr")
    ax_lr.set_xlabel("step")
    ax_lr.grid(alpha=0.3)
    fig.tight_layout()
    target = Path(out) if out is not None else Path(run_dir) / PLOT_FILE
    tmp = target.with_name(f".{target.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(target)
    return target
