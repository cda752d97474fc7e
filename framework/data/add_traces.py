"""Add the trace columns of :mod:`framework.data.traces` to an existing LeRobot v3.0 dataset.

For real-robot data that records ``observation.eef_pos`` (world frame, metres) and comes with a camera
calibration: :func:`add_traces` projects the end effector into every static camera and writes
``observation.trace.<short>`` (u, v) and ``observation.trace_valid.<short>`` into each data file, updates
``meta/info.json`` (features), ``meta/stats.json``, the ``stats/*`` columns of ``meta/episodes`` and the
parquet ``huggingface`` schema metadata, and stores the calibration in ``meta/cameras.json``.

For GR00T RoboCasa data (``preset="robocasa"``, ``dcvla data add-traces DATASET --robocasa``) the positions
are the base-relative ``state.end_effector_position_relative`` and the calibration is RoboCasa's two
base-mounted views (:mod:`framework.data.robocasa_cameras`): the base frame is the "world". A GR00T v2
download is merged into v3.0 first (``dcvla data merge``, which writes the ``state.<name>`` columns).

The update is atomic: the new dataset is built in a hidden sibling directory (unchanged files such as
videos are hard-linked, or copied where links are impossible), validated, and swapped in with two renames
(old -> backup, new -> root; the backup is then deleted). An error at any point leaves the original
dataset as it was; only the instant between the two renames has no dataset at ``root``.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from framework.core.errors import DatasetError, did_you_mean
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.meta import (
    CODEBASE_VERSION,
    EPISODES_GLOB,
    INFO_PATH,
    STATS_PATH,
    column_to_numpy,
    read_json,
)
from framework.data.robocasa_cameras import ROBOCASA_EEF_KEY, robocasa_calibration
from framework.data.stats import Stats, aggregate_stats, feature_stats, stats_to_json
from framework.data.traces import (
    EEF_POS_KEY,
    CameraCalibration,
    check_short_names,
    compute_traces,
    load_calibration,
    static_cameras,
    trace_features,
)

CAMERAS_PATH = "meta/cameras.json"  # calibration (framework extension of the format)
_FIRST_DEFAULT = "timestamp"  # new features go before the writer's default columns
_FIRST_EPISODE_META = "meta/episodes/chunk_index"  # new stats columns go before this one
PRESETS = ("robocasa",)  # built-in calibrations (no calibration file): RoboCasa's base-mounted views


def add_traces(
    dataset_root: Path,
    calibration_path: Path | None = None,
    cameras: Sequence[str] | None = None,
    overwrite: bool = False,
    preset: str | None = None,
    eef_key: str | None = None,
) -> list[str]:
    """Compute and store the trace columns of a dataset (``dcvla data add-traces DATASET --cameras CALIB``).

    Args:
        dataset_root: The LeRobot v3.0 dataset; it must have the feature ``observation.eef_pos``
            float32[3] (world frame, the frame of the calibration's extrinsics).
        calibration_path: YAML or JSON calibration in the ``meta/cameras.json`` schema (see
            :func:`~framework.data.traces.load_calibration`); its cameras are merged into
            ``meta/cameras.json``. None: use the dataset's own ``meta/cameras.json``.
        cameras: Static cameras to label (None: every static camera of the calibration). Each must be a
            camera feature of the dataset.
        overwrite: Recompute trace columns that already exist (otherwise that is an error).
        preset: ``"robocasa"``: no calibration file; RoboCasa's agentview cameras in the PandaOmron's base
            frame at the dataset's image sizes (``robocasa_cameras.robocasa_calibration``), with positions
            from ``state.end_effector_position_relative``. Excludes ``calibration_path``.
        eef_key: The float[3] feature holding the end-effector position in the calibration's world frame
            (None: ``observation.eef_pos``, or the preset's key).

    Returns:
        The columns added (or rewritten): ``observation.eef_pos`` first when it is copied from another
        ``eef_key`` (the 3-D trace target of SeeTraceAct), then trace and validity key per camera.

    Raises:
        DatasetError: Naming the file: the dataset is invalid, lacks ``observation.eef_pos`` or has
            non-finite positions, the calibration is missing or malformed, a camera is unknown or not
            static, or the columns exist and ``overwrite`` is False. The dataset is unchanged.
    """
    root = Path(dataset_root)
    info_path = root / INFO_PATH
    _check_v3(root)
    dataset = LeRobotV3Dataset(root)
    if preset is not None and preset not in PRESETS:
        raise DatasetError(info_path, f"unknown calibration preset {preset!r}{did_you_mean(preset, PRESETS)}")
    if preset is not None and calibration_path is not None:
        raise DatasetError(info_path, "give a calibration file or a preset (--robocasa), not both")
    if eef_key is None:
        eef_key = ROBOCASA_EEF_KEY if preset == "robocasa" else EEF_POS_KEY
    eef = dataset.features.get(eef_key)
    if eef is None or eef.get("shape") != [3] or eef.get("dtype") not in ("float32", "float64"):
        got = "absent" if eef is None else f"{eef.get('dtype')} {eef.get('shape')}"
        raise DatasetError(
            info_path,
            f"feature {eef_key!r} (float32[3], end-effector position in the world frame of the "
            f"calibration, metres) is needed to compute traces; got {got}",
        )
    if preset == "robocasa":
        source = info_path
        calibration = robocasa_calibration(dataset.features, info_path, cameras)
    else:
        source = root / CAMERAS_PATH if calibration_path is None else Path(calibration_path)
        if calibration_path is None and not source.is_file():
            raise DatasetError(
                source,
                "no camera calibration in the dataset; pass a calibration file (--cameras) or, for "
                "RoboCasa data, --robocasa",
            )
        calibration = load_calibration(source)
    selected = _select(dataset, calibration, cameras, source)
    features = trace_features(selected)
    if eef_key != EEF_POS_KEY:  # the 3-D trace target: the position in the calibration's world frame
        features = {EEF_POS_KEY: {"dtype": "float32", "shape": [3], "names": ["x", "y", "z"]}, **features}
    existing = [k for k in features if k in dataset.features]
    if existing and not overwrite:
        raise DatasetError(
            info_path,
            f"trace columns {existing} already exist; pass overwrite=True (--overwrite) to recompute",
        )
    tmp = root.parent / f".{root.name}.add-traces-{uuid.uuid4().hex[:8]}"
    try:
        data_files = sorted({dataset.data_file(e) for e in range(dataset.num_episodes)})
        episode_files = sorted(root.glob(EPISODES_GLOB))
        rewritten = {*data_files, *episode_files, info_path, root / STATS_PATH}
        writes_cameras = calibration_path is not None or preset is not None
        if writes_cameras:
            rewritten.add(root / CAMERAS_PATH)
        _link_tree(root, tmp, skip=rewritten)
        stats: dict[int, dict[str, Stats]] = {}
        for path in data_files:
            stats.update(
                _rewrite_data_file(
                    path, tmp / path.relative_to(root), calibration, selected, features, eef_key
                )
            )
        for path in episode_files:
            _rewrite_episodes(path, tmp / path.relative_to(root), stats)
        info = read_json(info_path)
        info["features"] = _insert(info["features"], features, _FIRST_DEFAULT)
        _write_json(tmp / INFO_PATH, info)
        old_stats = read_json(root / STATS_PATH) if (root / STATS_PATH).exists() else {}
        new_stats = stats_to_json(aggregate_stats([stats[e] for e in sorted(stats)]))
        _write_json(tmp / STATS_PATH, {**old_stats, **new_stats})
        if writes_cameras:
            _write_cameras(root / CAMERAS_PATH, tmp / CAMERAS_PATH, calibration)
        LeRobotV3Dataset(tmp)  # the result must read back before it replaces the original
        _swap(root, tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return list(features)


def _check_v3(root: Path) -> None:
    """A GR00T v2 dataset gets a message saying how to make the v3.0 dataset this tool rewrites."""
    info = read_json(root / INFO_PATH)
    version = info.get("codebase_version") if isinstance(info, dict) else None
    if version in ("v2.0", "v2.1"):
        raise DatasetError(
            root / INFO_PATH,
            f"codebase_version is {version!r} (GR00T LeRobot v2); add-traces writes LeRobot "
            f"{CODEBASE_VERSION} datasets: merge it first (dcvla data merge {root} --out NEW), which also "
            f"writes the modality slices such as {ROBOCASA_EEF_KEY!r} as columns",
        )


def _select(
    dataset: LeRobotV3Dataset,
    calibration: dict[str, CameraCalibration],
    cameras: Sequence[str] | None,
    source: Path,
) -> list[str]:
    selected = static_cameras(calibration) if cameras is None else list(cameras)
    if not selected:
        raise DatasetError(source, "no static camera (with extrinsics_world_to_camera) to project into")
    for cam in selected:
        if cam not in calibration:
            raise DatasetError(
                source, f"camera {cam!r} is not in the calibration{did_you_mean(cam, calibration)}"
            )
        if not calibration[cam].static:
            raise DatasetError(source, f"camera {cam!r} is not static: traces need world extrinsics")
        if cam not in dataset.camera_keys:
            raise DatasetError(
                dataset.root / INFO_PATH,
                f"calibrated camera {cam!r} is not a camera feature of the dataset "
                f"{dataset.camera_keys}{did_you_mean(cam, dataset.camera_keys)}",
            )
    check_short_names(selected)
    return selected


def _link_tree(root: Path, dst: Path, skip: set[Path]) -> None:
    """Recreate ``root`` at ``dst`` with hard links (copies where linking fails), leaving out ``skip``."""
    for folder, dirs, files in os.walk(root):
        here = Path(folder)
        target = dst / here.relative_to(root)
        target.mkdir(parents=True, exist_ok=True)
        for name in files:
            src = here / name
            if src in skip:
                continue
            if src.is_symlink():
                os.symlink(os.readlink(src), target / name)
                continue
            try:
                os.link(src, target / name)
            except OSError:
                shutil.copy2(src, target / name)
        dirs.sort()


def _insert(mapping: dict[str, Any], new: dict[str, Any], before: str) -> dict[str, Any]:
    """``mapping`` without the keys of ``new``, with ``new`` inserted before key ``before`` (or appended)."""
    kept = [(k, v) for k, v in mapping.items() if k not in new]
    cut = next((i for i, (k, _) in enumerate(kept) if k == before), len(kept))
    return dict(kept[:cut] + list(new.items()) + kept[cut:])


def _hf_feature(spec: dict) -> dict:
    if spec["shape"] == [1]:
        return {"dtype": spec["dtype"], "_type": "Value"}
    return {
        "feature": {"dtype": spec["dtype"], "_type": "Value"},
        "length": spec["shape"][0],
        "_type": "List",
    }


def _schema(old: pa.Schema, features: dict[str, dict]) -> pa.Schema:
    """The data schema with the trace fields inserted before ``timestamp`` and the HF metadata updated."""
    fields = {f.name: f for f in old}
    for key, spec in features.items():
        kind = pa.float32() if spec["shape"] == [1] else pa.list_(pa.float32(), spec["shape"][0])
        fields = _insert(fields, {key: pa.field(key, kind)}, _FIRST_DEFAULT)
    metadata = dict(old.metadata or {})
    try:
        hf = json.loads(metadata[b"huggingface"])
        hf_features = hf["info"]["features"]
        new_hf = {k: _hf_feature(v) for k, v in features.items()}
        hf["info"]["features"] = {
            name: new_hf[name] if name in new_hf else hf_features[name]
            for name in fields
            if name in new_hf or name in hf_features
        }
        metadata[b"huggingface"] = json.dumps(hf).encode()
    except (KeyError, TypeError, ValueError):
        pass  # no (or foreign) HF metadata: keep it as it is
    return pa.schema(list(fields.values()), metadata=metadata)


def _rewrite_data_file(
    src: Path,
    dst: Path,
    calibration: dict[str, CameraCalibration],
    cameras: list[str],
    features: dict[str, dict],
    eef_key: str,
) -> dict[int, dict[str, Stats]]:
    """Copy one data file with the trace columns, row group by row group; return per-episode stats."""
    try:
        parquet = pq.ParquetFile(src)
        schema = _schema(parquet.schema_arrow, features)
    except (pa.ArrowException, OSError) as exc:
        raise DatasetError(src, f"cannot read parquet file: {exc}") from exc
    values: dict[int, dict[str, list[np.ndarray]]] = {}
    dst.parent.mkdir(parents=True, exist_ok=True)
    with pq.ParquetWriter(dst, schema=schema, compression="snappy") as writer:
        for group in range(parquet.num_row_groups):
            try:
                table = parquet.read_row_group(group)
            except (pa.ArrowException, OSError) as exc:
                raise DatasetError(src, f"cannot read row group {group}: {exc}") from exc
            episodes = column_to_numpy(table.column("episode_index"))
            eef = column_to_numpy(table.column(eef_key))
            bad = ~np.isfinite(eef).all(axis=1)
            if bad.any():
                frames = column_to_numpy(table.column("frame_index"))[bad][:5].tolist()
                raise DatasetError(
                    src,
                    f"episode {int(episodes[bad][0])}: {eef_key} is not finite at frame(s) {frames}",
                )
            traces = compute_traces(eef, calibration, cameras)
            if EEF_POS_KEY in features and eef_key != EEF_POS_KEY:
                traces[EEF_POS_KEY] = eef.astype(np.float32)
            arrays = []
            for field in schema:
                if field.name not in traces:
                    arrays.append(table.column(field.name))
                elif pa.types.is_fixed_size_list(field.type):
                    flat = pa.array(traces[field.name].reshape(-1), type=pa.float32())
                    arrays.append(pa.FixedSizeListArray.from_arrays(flat, field.type.list_size))
                else:
                    arrays.append(pa.array(traces[field.name], type=pa.float32()))
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema), row_group_size=max(len(table), 1))
            for ep in np.unique(episodes):
                rows = episodes == ep
                per_key = values.setdefault(int(ep), {k: [] for k in traces})
                for key, column in traces.items():
                    per_key[key].append(column[rows])
    return {
        ep: {k: feature_stats(np.concatenate(parts)) for k, parts in per_key.items()}
        for ep, per_key in values.items()
    }


def _rewrite_episodes(src: Path, dst: Path, stats: dict[int, dict[str, Stats]]) -> None:
    """Copy one ``meta/episodes`` file with the new ``stats/<key>/<stat>`` columns."""
    table = pq.read_table(src)
    episodes = column_to_numpy(table.column("episode_index")).tolist()
    missing = [e for e in episodes if e not in stats]
    if missing:
        raise DatasetError(src, f"episodes {missing[:5]} have no rows in the data files")
    columns: dict[str, pa.Array] = {}
    for key in stats[episodes[0]]:
        for stat in stats[episodes[0]][key]:
            cells = [np.asarray(stats[e][key][stat]).tolist() for e in episodes]
            columns[f"stats/{key}/{stat}"] = pa.array(cells)
    kept = {name: table.column(name) for name in table.column_names}
    merged = _insert(kept, columns, _FIRST_EPISODE_META)
    dst.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(merged, metadata=table.schema.metadata), dst, compression="snappy")


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=4, ensure_ascii=False))


def _write_cameras(old: Path, new: Path, calibration: dict[str, CameraCalibration]) -> None:
    """``meta/cameras.json``: the dataset's entries, replaced or extended by the calibration file's."""
    merged = read_json(old) if old.exists() else {}
    if not isinstance(merged, dict):
        raise DatasetError(old, "expected {camera_key: calibration}")
    merged.update({key: cam.to_json() for key, cam in calibration.items()})
    _write_json(new, merged)


def _swap(root: Path, new: Path) -> None:
    """Replace ``root`` by ``new`` with two renames; restore ``root`` if the second one fails."""
    backup = root.parent / f".{root.name}.backup-{uuid.uuid4().hex[:8]}"
    os.replace(root, backup)
    try:
        os.replace(new, root)
    except BaseException:
        os.replace(backup, root)
        raise
    shutil.rmtree(backup, ignore_errors=True)
