"""``open_dataset``: the reader for a dataset directory, chosen by ``meta/info.json`` ``codebase_version``."""

from __future__ import annotations

from pathlib import Path
from typing import TypeAlias

from framework.core.errors import DatasetError
from framework.data.gr00t_v2 import V2_VERSIONS, Gr00tV2Dataset
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.meta import CODEBASE_VERSION, INFO_PATH, read_json

Dataset: TypeAlias = LeRobotV3Dataset | Gr00tV2Dataset  # every reader presents the same interface


def open_dataset(root: str | Path, validate: bool = True) -> Dataset:
    """Open a LeRobot v3.0 dataset or a GR00T-style LeRobot v2.x one (``meta/modality.json``).

    Args:
        root: The dataset directory.
        validate: Check the data files against the episode metadata at once.

    Returns:
        A :class:`LeRobotV3Dataset` for ``"v3.0"``, a :class:`Gr00tV2Dataset` for ``"v2.0"``/``"v2.1"``.

    Raises:
        DatasetError: No readable ``meta/info.json``, or a version neither reader accepts.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(root, "dataset directory does not exist")
    info = read_json(root / INFO_PATH)
    version = info.get("codebase_version") if isinstance(info, dict) else None
    if version == CODEBASE_VERSION:
        return LeRobotV3Dataset(root, validate=validate)
    if version in V2_VERSIONS:
        return Gr00tV2Dataset(root, validate=validate)
    raise DatasetError(
        root / INFO_PATH,
        f"codebase_version is {version!r}; expected {CODEBASE_VERSION!r} (LeRobot v3.0) or one of "
        f"{list(V2_VERSIONS)} (GR00T LeRobot v2 with meta/modality.json)",
    )
