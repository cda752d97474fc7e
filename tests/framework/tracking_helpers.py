"""Read tracker files back independently of dcvla: W&B's offline ``.wandb`` log and TensorBoard events.

The ``.wandb`` file is W&B's transaction log: a 7-byte header (``:W&B``, the magic ``0xBEE1`` little
endian, version 0) then LevelDB's log format: 32 KiB blocks of records, each a 7-byte header (CRC32C
uint32, length uint16, both little endian, then the type: 1 full, 2 first, 3 middle, 4 last) and its
bytes; a block's tail shorter than a header is zero padding. Each record is a protobuf
``wandb_internal_pb2.Record`` (wandb's own message definitions).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

BLOCK = 32 * 1024
HEADER = 7


def wandb_records(path: Path) -> list[Any]:
    """The ``Record`` messages of a ``.wandb`` file, in order."""
    from wandb.proto import wandb_internal_pb2

    data = Path(path).read_bytes()
    assert data[:4] == b":W&B" and struct.unpack("<H", data[4:6])[0] == 0xBEE1, data[:7]
    records, pending, pos = [], b"", HEADER
    while pos + HEADER <= len(data):
        left_in_block = BLOCK - pos % BLOCK
        if left_in_block < HEADER:
            pos += left_in_block
            continue
        _crc, length, kind = struct.unpack("<IHB", data[pos : pos + HEADER])
        if kind == 0 and length == 0:  # padding (or a preallocated, unwritten tail)
            pos += left_in_block
            continue
        chunk = data[pos + HEADER : pos + HEADER + length]
        pos += HEADER + length
        if kind == 1:
            pending = chunk
        elif kind == 2:
            pending = chunk
            continue
        elif kind == 3:
            pending += chunk
            continue
        else:
            pending += chunk
        record = wandb_internal_pb2.Record()
        record.ParseFromString(pending)
        records.append(record)
        pending = b""
    return records


def wandb_run(run_dir: Path) -> dict[str, Any]:
    """The offline runs under ``run_dir/wandb``: ``{run_id: {"config", "history", "job_type", "name"}}``.

    ``config`` is the run's config (nested, from every config update), ``history`` the list of logged rows
    ``{key: value}`` (``_step`` included).
    """
    runs: dict[str, Any] = {}
    for log in sorted((Path(run_dir) / "wandb").glob("offline-run-*/run-*.wandb")):
        config: dict[str, Any] = {}
        history: list[dict[str, Any]] = []
        info: dict[str, Any] = {}
        for record in wandb_records(log):
            kind = record.WhichOneof("record_type")
            if kind == "run":
                info = {
                    "id": record.run.run_id,
                    "name": record.run.display_name,
                    "job_type": record.run.job_type,
                    "group": record.run.run_group,
                }
                updates = record.run.config.update
            elif kind == "config":
                updates = record.config.update
            elif kind == "history":
                history.append(
                    {
                        "/".join(i.nested_key) if i.nested_key else i.key: json.loads(i.value_json)
                        for i in record.history.item
                    }
                )
                continue
            else:
                continue
            for item in updates:
                key = item.nested_key[0] if item.nested_key else item.key
                if key != "_wandb":
                    config[key] = json.loads(item.value_json)
        runs.setdefault(info["id"], {"config": {}, "history": [], **info})
        runs[info["id"]]["config"].update(config)
        runs[info["id"]]["history"] += history
    return runs


def tensorboard_events(log_dir: Path) -> Any:
    """A reloaded ``EventAccumulator`` of ``log_dir`` (every event kept, images and texts included)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0, "images": 0, "tensors": 0})
    return acc.Reload()
