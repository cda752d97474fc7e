"""Output of the benches: a rich table on the console and an atomically written JSON file."""

from __future__ import annotations

import json
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from framework.core.atomic import atomic_write_text


def machine() -> dict[str, Any]:
    """What the figures were measured on (host, CPU threads, torch, CUDA device)."""
    info: dict[str, Any] = {
        "host": platform.node(),
        "processor": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
    }
    if torch.cuda.is_available():
        info["cuda_device"] = torch.cuda.get_device_name(0)
    return info


def fmt(value: Any, digits: int = 3) -> str:
    """A table cell: floats to ``digits`` significant digits, None as ``-``."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def print_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Print a rich table (cells through :func:`fmt`)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(*columns, title=title)
    for row in rows:
        table.add_row(*(fmt(v) for v in row))
    Console().print(table)


def write_json(path: str | Path | None, payload: dict[str, Any]) -> None:
    """Write ``payload`` (plus :func:`machine`) to ``path`` atomically; None writes nothing."""
    if path is None:
        return
    atomic_write_text(Path(path), json.dumps({**payload, "machine": machine()}, indent=2) + "\n")
