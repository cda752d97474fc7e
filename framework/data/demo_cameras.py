"""The per-task demo camera (``data.demo_cameras``): which view of a demonstration each task is read from.

The paper picks, per task, the demonstration camera view that best captures its execution (§4,
RoboCasa-DC). ``data.demo_cameras`` maps a task to a camera key of the demo dataset::

    data:
      demo_cameras:
        CloseDrawer: observation.images.right_view   # a task name ...
        open the microwave door: observation.images.left_view   # ... or an instruction

A key matches an episode when it is one of the episode's names (:func:`episode_names` in training and
export; the evaluation episode's task and instruction in ``dcvla eval``; a reset's ``task`` and ``prompt``
at the policy server), tried in that order: the task name before the instruction. An episode no key
matches reads the default camera: the method's own demo camera (e.g. ``method.demo_camera`` of UniSkill),
else the demo dataset's first camera. Training, evaluation, the server, the MCAP exporter and the benches
all choose through :meth:`framework.data.demos.DemoProcessor.camera_of`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from framework.core.errors import InvalidInputError, did_you_mean

FIELD = "data.demo_cameras"  # the config field, named in errors
BENCHMARK_FILE = "benchmark.json"  # meta/ file of a tabletop dataset: {"episodes": [{"task", ...}]}
MERGE_FILE = "merge.json"  # meta/ file of a merged dataset: {"episodes": [{"episode_index", "source"}]}


def mapped_camera(demo_cameras: Mapping[str, str], names: Iterable[str]) -> str | None:
    """The camera of the first of ``names`` that ``demo_cameras`` maps (None: no name is mapped)."""
    for name in names:
        if name in demo_cameras:
            return demo_cameras[name]
    return None


def check_demo_cameras(demo_cameras: Mapping[str, str], root: Path | str, cameras: Sequence[str]) -> None:
    """Refuse a mapped camera that the demo dataset at ``root`` does not have.

    Args:
        demo_cameras: ``{task or instruction: camera key}``.
        root: The demo dataset (named in the error).
        cameras: Its camera keys.

    Raises:
        InvalidInputError: Naming ``data.demo_cameras[<key>]``, the camera, the dataset and its cameras.
    """
    for key, camera in demo_cameras.items():
        if camera not in cameras:
            raise InvalidInputError(
                f"{FIELD}[{key!r}]: camera {camera!r} is not a camera of the demo dataset {root}"
                f"{did_you_mean(str(camera), cameras)}; its cameras: {', '.join(cameras) or 'none'}"
            )


def _merged_task(source: Any) -> list[str]:
    """A merge source directory's name and, for ``<robot>.<Task>`` (GR00T's layout), its ``<Task>`` part."""
    name = Path(str(source)).name
    return [name, name.rsplit(".", 1)[-1]] if "." in name else [name]


def dataset_episode_names(dataset: Any) -> list[tuple[str, ...]]:
    """Every episode's names, by episode index (:func:`episode_names`), reading the meta files once."""
    recorded: dict[int, list[str]] = {}
    bench = dataset.read_meta_json(BENCHMARK_FILE)
    if isinstance(bench, dict) and isinstance(bench.get("episodes"), list):
        for index, row in enumerate(bench["episodes"]):
            if isinstance(row, dict) and isinstance(row.get("task"), str):
                recorded.setdefault(index, []).append(row["task"])
    merge = dataset.read_meta_json(MERGE_FILE)
    if isinstance(merge, dict) and isinstance(merge.get("episodes"), list):
        for row in merge["episodes"]:
            if isinstance(row, dict) and isinstance(row.get("episode_index"), int) and "source" in row:
                recorded.setdefault(row["episode_index"], []).extend(_merged_task(row["source"]))
    return [
        tuple(dict.fromkeys([*recorded.get(index, []), *episode.tasks]))
        for index, episode in enumerate(dataset.episodes)
    ]


def episode_names(dataset: Any, episode: int) -> tuple[str, ...]:
    """The names a ``data.demo_cameras`` key can match for one dataset episode, most specific first.

    The benchmark task the dataset records (a tabletop dataset's ``meta/benchmark.json``), the source a
    merged dataset took the episode from (``meta/merge.json``: the directory name and, for GR00T's
    ``single_panda_gripper.<Task>``, ``<Task>``), then the episode's instructions (its tasks).
    """
    return dataset_episode_names(dataset)[episode]
