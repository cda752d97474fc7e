"""GR00T's ``meta/modality.json``: named slices of the state/action vectors, camera and language keys.

The file (as written by Isaac-GR00T and RoboCasa's converter) looks like::

    {"state":  {"end_effector_position_relative": {"start": 0, "end": 3}, ...},
     "action": {"end_effector_position": {"start": 5, "end": 8, "original_key": "action"}, ...},
     "video":  {"left_view": {"original_key": "observation.images.left_view"}, ...},
     "annotation": {"human.action.task_description": {}, "human.validity": {}}}

``state`` entries slice ``observation.state`` and ``action`` entries slice ``action`` unless they name
another ``original_key``. Annotation entries name the parquet column ``annotation.<name>`` (or their
``original_key``), whose int values index ``meta/tasks.jsonl``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from framework.core.errors import DatasetError
from framework.data.meta import read_json

MODALITY_PATH = "meta/modality.json"  # GR00T's modality description
_DEFAULT_ORIGINAL = {"state": "observation.state", "action": "action"}  # vector each group slices
# Annotation columns tried, in order, for the instruction (the first present is the language source).
INSTRUCTION_ANNOTATIONS = (
    "annotation.human.action.task_description",
    "annotation.human.task_description",
    "annotation.human.coarse_action",
)


@dataclass(frozen=True)
class Slice:
    """One named sub-vector of a state/action feature."""

    key: str  # the presented feature name, e.g. "state.gripper_qpos"
    original_key: str  # the parquet column it slices, e.g. "observation.state"
    start: int  # first dimension (inclusive)
    end: int  # last dimension (exclusive)


@dataclass(frozen=True)
class Modality:
    """A parsed ``meta/modality.json``."""

    slices: dict[str, Slice] = field(default_factory=dict)  # presented key -> slice
    videos: dict[str, str] = field(default_factory=dict)  # "video.<name>" -> original camera feature
    annotations: dict[str, str] = field(default_factory=dict)  # "annotation.<name>" -> parquet column

    @property
    def instruction_column(self) -> str | None:
        """The annotation column holding the instruction's task index (None: use ``task_index``)."""
        for key in INSTRUCTION_ANNOTATIONS:
            if key in self.annotations:
                return self.annotations[key]
        return next((c for k, c in self.annotations.items() if "task_description" in k), None)


def _int(path: Path, where: str, value: object) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise DatasetError(path, f"{where}: expected a non-negative int, got {value!r}")
    return value


def parse_modality(path: Path, data: object, features: dict[str, dict]) -> Modality:
    """Validate a modality description against ``info.json`` features.

    Args:
        path: The file (for error messages).
        data: The parsed JSON.
        features: ``info.json`` features, to check original keys and slice bounds.

    Returns:
        The modality.
    """
    if not isinstance(data, dict):
        raise DatasetError(path, "expected a JSON object with 'state', 'action', 'video', 'annotation'")
    slices: dict[str, Slice] = {}
    for group in ("state", "action"):
        entries = data.get(group) or {}
        if not isinstance(entries, dict):
            raise DatasetError(path, f"{group}: expected an object of {{name: {{start, end}}}}")
        for name, spec in entries.items():
            where = f"{group}.{name}"
            if not isinstance(spec, dict):
                raise DatasetError(path, f"{where}: expected an object with 'start' and 'end'")
            original = spec.get("original_key", _DEFAULT_ORIGINAL[group])
            feature = features.get(original)
            if feature is None or len(feature.get("shape", [])) != 1:
                raise DatasetError(
                    path, f"{where}: original_key {original!r} is not a vector feature of meta/info.json"
                )
            start, end = (
                _int(path, f"{where}.start", spec.get("start")),
                _int(path, f"{where}.end", spec.get("end")),
            )
            if not start < end <= feature["shape"][0]:
                raise DatasetError(
                    path,
                    f"{where}: start {start} / end {end} must satisfy start < end <= {feature['shape'][0]} "
                    f"(the width of {original!r})",
                )
            slices[where] = Slice(where, original, start, end)
    videos: dict[str, str] = {}
    for name, spec in (data.get("video") or {}).items():
        original = (spec or {}).get("original_key", f"observation.images.{name}")
        if features.get(original, {}).get("dtype") not in ("video", "image"):
            raise DatasetError(path, f"video.{name}: original_key {original!r} is not a camera feature")
        videos[f"video.{name}"] = original
    annotations = {
        f"annotation.{name}": (spec or {}).get("original_key", f"annotation.{name}")
        for name, spec in (data.get("annotation") or {}).items()
    }
    return Modality(slices, videos, annotations)


def load_modality(root: Path, features: dict[str, dict]) -> Modality:
    """Read ``meta/modality.json`` of a dataset (an empty modality when the file is absent)."""
    path = root / MODALITY_PATH
    if not path.exists():
        return Modality()
    return parse_modality(path, read_json(path), features)
