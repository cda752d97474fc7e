"""``dcvla data generate tabletop``: the benchmark's LeRobot v3.0 datasets, paired as in RoboCasa-DC.

Output layout (``out``)::

    robot/               Panda training episodes: cameras front, side, wrist; state, action, end-effector
                         position (world and robot base frame), trace labels of the static cameras;
                         meta/cameras.json (calibration), meta/benchmark.json (task, seed, initial state)
    demos_gr1/           one GR1 humanoid demonstration per robot episode, from the same initial object
                         state, seen by the task's demo camera (``observation.images.demo``);
                         meta/pairing.json pairs each with its robot episode
    demos_panda/         the same-embodiment demos of the robot episodes: each episode itself, seen by
                         its task's demo camera (a copy of that camera's frames, no extra rendering)
    eval/seeds.json      the evaluation seeds per task, each with its initial object state, the episode
                         index of its paired demos below and its split: "unseen" (a task without training
                         episodes) or "seen" (a held-out initial state of a training task)
    eval/demos_gr1/      the cross-embodiment demo of each evaluation seed (GR1)
    eval/demos_panda/    the same-embodiment demo of each evaluation seed (Panda, randomized visuals so the
                         policy never sees its own first frame copied)
    benchmark.json       the generation settings, the datasets and the experts' success counts

How an episode is made (a *slot*: task, split, index): candidate seeds are derived from the generation
seed, the task, the split and the index, and tried in turn. For each candidate the Panda expert runs with
its cameras on; if it succeeds, the GR1 expert runs from the Panda's initial object state with the demo
camera on; the slot keeps the first candidate both solve. Failed episodes are counted and never written.
(Until issue 31 each candidate was first probed physics-only and the successful ones replayed with cameras:
with experts at 95-100 % the probes cost a third of a slot and saved only the rare failed renders.)

Resuming: every finished slot is written atomically to ``out/.staging/`` (one compressed ``.npz`` each,
failures included), so a killed run restarts where it stopped and, because each slot depends only on the
settings and its own identity, yields the same datasets as an uninterrupted one, with any number of
workers. The datasets are assembled from the staged slots at the end, each one atomically. A finished
benchmark that lacks evaluation seeds the settings ask for (made before the seen tasks got held-out seeds)
gets its evaluation part made again, the training episodes kept (:func:`missing_eval_slots`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing
import shutil
import time
import zipfile
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from framework.benchmarks.tabletop.files import (
    DEMO_PANDA_SET,
    DEMO_SET,
    ENV_CAMERAS,
    EVAL_DIR,
    EVAL_GR1_SET,
    EVAL_PANDA_SET,
    MANIFEST,
    ROBOT_SET,
    SEEDS_FILE,
)
from framework.core.atomic import atomic_write_file, atomic_write_text
from framework.core.errors import InvalidInputError

log = logging.getLogger(__name__)

STAGING = ".staging"  # finished slots, one file each (removed once every dataset is assembled)
ROBOT_CAMERAS = ENV_CAMERAS  # cameras of the robot dataset (the policy's views)
DEMO_KEY = "observation.images.demo"  # the demo camera's images in the demo datasets
SPLIT_IDS = {"train": 0, "eval": 1}  # keeps training and evaluation seeds apart


@dataclasses.dataclass(frozen=True)
class GenerationConfig:
    """What ``dcvla data generate tabletop`` writes."""

    tasks: tuple[str, ...]  # task names (``framework.benchmarks.tabletop.tasks.TASKS``), in output order
    split: str | None = None  # a split (splits.SPLITS): training episodes only for its seen tasks; eval
    # seeds for its unseen tasks and held-out seeds for its seen ones (None: both for every task)
    episodes: int = 10  # Panda training episodes per task, each paired with a GR1 demo
    eval_seeds: int = 5  # evaluation seeds per task, each with a GR1 and a Panda demo
    image_size: int = 128  # square camera images, pixels
    fps: int = 20  # control frequency = frames per second of the datasets
    seed: int = 0  # generation seed: same seed and settings, same datasets
    max_attempts: int = 8  # candidate seeds tried per slot before the slot is given up
    vcodec: str = "libsvtav1"  # video codec of the datasets ("libsvtav1" or "h264")
    # debugging switch: the robot's state also holds every object's position and joint positions
    # (TabletopEnv privileged_state), in the datasets and at evaluation
    privileged_state: bool = False

    def __post_init__(self) -> None:
        from framework.benchmarks.tabletop.tasks import TASKS

        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown or not self.tasks:
            raise InvalidInputError(
                f"--tasks: unknown task(s) {unknown or '(none given)'}; known: {', '.join(TASKS)}"
            )
        if self.split is not None:
            from framework.benchmarks.tabletop.splits import get_split

            get_split(self.split)
        if len(set(self.tasks)) != len(self.tasks):
            raise InvalidInputError(f"--tasks: duplicates in {list(self.tasks)}")
        for name in ("episodes", "eval_seeds"):
            if getattr(self, name) < 0:
                raise InvalidInputError(
                    f"--{name.replace('_', '-')}: must be >= 0, got {getattr(self, name)}"
                )
        if self.image_size < 16:
            raise InvalidInputError(f"--image-size: must be >= 16, got {self.image_size}")
        if self.max_attempts < 1:
            raise InvalidInputError(f"--max-attempts: must be >= 1, got {self.max_attempts}")

    def to_json(self) -> dict[str, Any]:
        """The settings as written to the manifest (what a resumed run must match)."""
        return {**dataclasses.asdict(self), "tasks": list(self.tasks)}


@dataclasses.dataclass(frozen=True)
class Slot:
    """One paired episode to make: a training pair or an evaluation seed."""

    task: str  # task name
    split: str  # "train" or "eval"
    index: int  # 0-based, per task and split

    @property
    def name(self) -> str:
        """Its staging file name."""
        return f"{self.task}-{self.split}-{self.index:05d}"


def candidate_seed(config: GenerationConfig, slot: Slot, attempt: int) -> int:
    """The environment seed of ``attempt`` for ``slot``: a pure function of the settings and the slot."""
    task_id = zlib.crc32(slot.task.encode())
    sequence = np.random.SeedSequence([config.seed, task_id, SPLIT_IDS[slot.split], slot.index, attempt])
    return int(sequence.generate_state(1, np.uint32)[0] & 0x7FFFFFFF)


def trained_tasks(config: GenerationConfig) -> tuple[str, ...]:
    """The tasks that get training episodes: the split's seen tasks, or every task without a split."""
    from framework.benchmarks.tabletop.splits import trained_tasks as split_trained_tasks

    return split_trained_tasks(config.split, config.tasks)


def eval_split(config: GenerationConfig, task: str) -> str:
    """``"seen"`` for a task the benchmark trains on (its seeds are held-out states), else ``"unseen"``."""
    return "seen" if task in trained_tasks(config) else "unseen"


def slots(config: GenerationConfig) -> list[Slot]:
    """Every slot of a generation, in output order (task-major, training then evaluation).

    Every task gets evaluation seeds: the unseen tasks of a split, and held-out seeds of the trained tasks,
    whose initial states are disjoint from the training episodes' (their seeds come from another part of
    the seed sequence, :func:`candidate_seed`).
    """
    out = [Slot(t, "train", i) for t in trained_tasks(config) for i in range(config.episodes)]
    return out + [Slot(t, "eval", i) for t in config.tasks for i in range(config.eval_seeds)]


# ----------------------------------------------------------------------------------------- rollouts


@dataclasses.dataclass
class Rollout:
    """What one expert episode recorded (frame t: the observation before action t)."""

    success: bool  # the task's success predicate held at the end
    actions: np.ndarray  # (T, A) float32
    states: np.ndarray  # (T, S) float32 proprioceptive state
    eef_pos: np.ndarray  # (T, 3) float32 end effector, world frame
    eef_pos_base: np.ndarray  # (T, 3) float32 end effector, robot base frame
    images: dict[str, np.ndarray]  # camera -> (T, H, W, 3) uint8, standard orientation
    initial_state: dict[str, np.ndarray]  # the objects' initial state (``env.object_state()``)


def rollout(env: Any, seed: int, initial_state: Mapping[str, np.ndarray] | None = None) -> Rollout:
    """Run the task's scripted expert in ``env`` from ``reset(seed)`` (optionally a given object state).

    Args:
        env: A :class:`~framework.benchmarks.tabletop.env.TabletopEnv`.
        seed: Its reset seed.
        initial_state: Object state to start from instead of the seed's (pairing across embodiments).

    Returns:
        The recorded :class:`Rollout` (images only for the env's cameras).
    """
    from framework.benchmarks.tabletop.experts import make_expert

    options = None if initial_state is None else {"object_state": initial_state}
    obs, _ = env.reset(seed=seed, options=options)
    start = env.object_state()  # copies, taken before the first step
    expert = make_expert(env)
    actions, states, eef, eef_base = [], [], [], []
    images: dict[str, list[np.ndarray]] = {cam: [] for cam in obs.get("images", {})}
    success = False
    for _ in range(env.spec_task.max_steps):
        action = np.asarray(expert.act(obs), np.float32)
        states.append(np.asarray(obs["state"], np.float32))
        eef.append(np.asarray(env.eef_pos(), np.float32))
        eef_base.append(np.asarray(env.eef_pos_base(), np.float32))
        for cam, frames in images.items():
            frames.append(obs["images"][cam])
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        success = bool(info["success"])
        if terminated or truncated or expert.done:  # episodes end at success, as in RoboCasa's datasets
            break
    return Rollout(
        success=success,
        actions=np.stack(actions),
        states=np.stack(states),
        eef_pos=np.stack(eef),
        eef_pos_base=np.stack(eef_base),
        images={cam: np.stack(frames) for cam, frames in images.items()},
        initial_state=start,
    )


class EnvPool:
    """Environments of one worker, made once per (task, robot, cameras, randomization) and reused.

    Only the current task's environments are kept: a robosuite env with an offscreen renderer holds a few
    hundred MB, and slots come task by task, so switching tasks closes the previous task's envs.
    """

    def __init__(self, image_size: int, privileged_state: bool = False) -> None:
        self.image_size = image_size
        self.privileged_state = privileged_state
        self._envs: dict[tuple, Any] = {}

    def get(self, task: str, robot: str, cameras: Sequence[str], randomize: bool = False) -> Any:
        """The cached environment (built on first use)."""
        key = (task, robot, tuple(cameras), randomize)
        if any(k[0] != task for k in self._envs):
            self.close()
        if key not in self._envs:
            from framework.benchmarks.tabletop.env import TabletopEnv

            self._envs[key] = TabletopEnv(
                task,
                robot=robot,
                cameras=tuple(cameras),
                image_size=self.image_size,
                visual_randomization=randomize,
                privileged_state=self.privileged_state,
            )
        return self._envs[key]

    def close(self) -> None:
        """Close every environment."""
        for env in self._envs.values():
            env.close()
        self._envs.clear()


@dataclasses.dataclass
class SlotResult:
    """The outcome of one slot, as staged."""

    slot: Slot  # which slot
    seed: int | None  # the seed that worked (None: every attempt failed)
    trials: dict[str, int]  # expert runs per embodiment ("panda", "demo": the cross-embodiment demonstrator)
    successes: dict[str, int]  # successful expert runs per embodiment
    lengths: dict[str, int]  # frames of the written episodes per dataset
    seconds: float  # wall time of the slot


def make_slot(
    config: GenerationConfig, slot: Slot, envs: EnvPool
) -> tuple[SlotResult, dict[str, np.ndarray]]:
    """Find a seed both experts solve, rendering each candidate's episodes as it runs.

    Returns:
        The result and the arrays to stage (empty when the slot failed): ``robot/...`` keys for a training
        slot's Panda episode, ``gr1/...`` for the GR1 demo, ``panda_demo/...`` for an evaluation slot's
        Panda demo; plus ``initial_state.<prefix>/<object>`` arrays (each episode's own start state).
    """
    from framework.benchmarks.tabletop.tasks import TASKS

    spec = TASKS[slot.task]
    demo_cam = spec.demo_camera
    demo_robot = _demonstrator(slot.task)
    trials = {"panda": 0, "demo": 0}  # "demo": the cross-embodiment demonstrator (GR1 or a substitute)
    successes = {"panda": 0, "demo": 0}
    start = time.perf_counter()
    for attempt in range(config.max_attempts):
        seed = candidate_seed(config, slot, attempt)
        trials["panda"] += 1
        if slot.split == "train":
            panda = rollout(envs.get(slot.task, "panda", ROBOT_CAMERAS), seed)
        else:  # the same-embodiment demo of an evaluation seed, re-coloured (the policy never sees it)
            panda = rollout(envs.get(slot.task, "panda", (demo_cam,), randomize=True), seed)
        if not panda.success:
            continue
        successes["panda"] += 1
        trials["demo"] += 1
        demo = rollout(envs.get(slot.task, demo_robot, (demo_cam,)), seed, panda.initial_state)
        if not demo.success:
            continue
        successes["demo"] += 1
        arrays: dict[str, np.ndarray] = {}
        if slot.split == "train":
            arrays.update(_pack("robot", panda))
            # the same-embodiment demo: the episode itself, seen by the task's demo camera (no new render)
            own = dataclasses.replace(panda, images={demo_cam: panda.images[demo_cam]})
            arrays.update(_pack("panda_demo", own, {demo_cam: DEMO_KEY}))
        else:
            arrays.update(_pack("panda_demo", panda, {demo_cam: DEMO_KEY}))
        arrays.update(_pack("gr1", demo, {demo_cam: DEMO_KEY}, video_only=True))
        lengths = {k.split("/")[0]: len(v) for k, v in arrays.items() if k.endswith(f"/{DEMO_KEY}")}
        return SlotResult(slot, seed, trials, successes, lengths, time.perf_counter() - start), arrays
    return SlotResult(slot, None, trials, successes, {}, time.perf_counter() - start), {}


def _pack(
    prefix: str, run: Rollout, rename: Mapping[str, str] | None = None, video_only: bool = False
) -> dict[str, np.ndarray]:
    """The arrays of one episode under ``prefix/``.

    ``video_only`` drops state and action: a cross-embodiment demo is a video (with the end-effector
    path), and a substitute demonstrator's state/action spaces differ from the GR1's.
    """
    out = {f"initial_state.{prefix}/{name}": np.asarray(v) for name, v in run.initial_state.items()}
    out |= {
        f"{prefix}/observation.eef_pos": run.eef_pos,
        f"{prefix}/observation.eef_pos_base": run.eef_pos_base,
    }
    if not video_only:
        out |= {f"{prefix}/action": run.actions, f"{prefix}/observation.state": run.states}
    for cam, frames in run.images.items():
        key = (rename or {}).get(cam, f"observation.images.{cam}")
        out[f"{prefix}/{key}"] = frames
    return out


# ------------------------------------------------------------------------------------------ staging


def _staged_path(out: Path, slot: Slot) -> Path:
    return out / STAGING / f"{slot.name}.npz"


def stage(out: Path, result: SlotResult, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write a slot atomically (a temporary file renamed into place)."""
    path = _staged_path(out, result.slot)
    meta = {
        "slot": dataclasses.asdict(result.slot),
        "seed": result.seed,
        "trials": result.trials,
        "successes": result.successes,
        "lengths": result.lengths,
        "seconds": result.seconds,
    }
    header = np.frombuffer(json.dumps(meta).encode(), np.uint8)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a bare path
            np.savez_compressed(f, __meta__=header, **arrays)

    atomic_write_file(path, write)
    return path


def load_staged(out: Path, slot: Slot) -> tuple[SlotResult, dict[str, np.ndarray]] | None:
    """A staged slot (None if it is not staged yet)."""
    path = _staged_path(out, slot)
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            meta = json.loads(bytes(data["__meta__"]).decode())
            arrays = {k: data[k] for k in data.files if k != "__meta__"}
    except (OSError, ValueError, KeyError, EOFError, zlib.error, zipfile.BadZipFile) as exc:
        raise InvalidInputError(
            f"{path}: unreadable staged slot ({exc}); delete it to regenerate it"
        ) from exc
    result = SlotResult(
        Slot(**meta["slot"]),
        meta["seed"],
        meta["trials"],
        meta["successes"],
        meta["lengths"],
        meta["seconds"],
    )
    if result.slot != slot:
        raise InvalidInputError(f"{path}: holds slot {result.slot}, expected {slot}")
    return result, arrays


_WORKER_ENVS: EnvPool | None = None


def _worker_init(image_size: int, privileged_state: bool) -> None:
    global _WORKER_ENVS
    _WORKER_ENVS = EnvPool(image_size, privileged_state)


def _worker_run(job: tuple[GenerationConfig, Slot, str]) -> SlotResult:
    config, slot, out = job
    assert _WORKER_ENVS is not None
    result, arrays = make_slot(config, slot, _WORKER_ENVS)
    stage(Path(out), result, arrays)
    return result


def run_slots(
    config: GenerationConfig,
    out: Path,
    todo: Sequence[Slot],
    workers: int,
    on_done: Callable[[SlotResult], None],
) -> None:
    """Make and stage ``todo`` with ``workers`` processes (1: in this process)."""
    if workers <= 1 or len(todo) <= 1:
        envs = EnvPool(config.image_size, config.privileged_state)
        try:
            for slot in todo:
                result, arrays = make_slot(config, slot, envs)
                stage(out, result, arrays)
                on_done(result)
        finally:
            envs.close()
        return
    context = multiprocessing.get_context("spawn")  # MuJoCo's GL contexts do not survive a fork
    with context.Pool(
        workers, initializer=_worker_init, initargs=(config.image_size, config.privileged_state)
    ) as pool:
        jobs = [(config, slot, str(out)) for slot in todo]
        for result in pool.imap_unordered(_worker_run, jobs):
            on_done(result)


# ----------------------------------------------------------------------------------------- assembly


def _all_staged(
    out: Path, every: Sequence[Slot], results: list[SlotResult]
) -> Iterator[tuple[SlotResult, dict]]:
    """The staged slots of ``every`` in order, each result also appended to ``results``."""
    for slot in every:
        loaded = load_staged(out, slot)
        if loaded is None:
            raise RuntimeError(f"{_staged_path(out, slot)}: missing after generation")
        results.append(loaded[0])
        yield loaded


def _vector_features(prefix: str, arrays: Mapping[str, np.ndarray]) -> dict[str, dict]:
    out = {}
    for key, value in arrays.items():
        if key.startswith(f"{prefix}/") and value.dtype != np.uint8:
            name = key[len(prefix) + 1 :]
            out[name] = {"dtype": "float32", "shape": [int(value.shape[1])], "names": None}
    return out


def _camera_features(prefix: str, arrays: Mapping[str, np.ndarray]) -> dict[str, dict]:
    out = {}
    for key, value in arrays.items():
        if key.startswith(f"{prefix}/") and value.dtype == np.uint8:
            out[key[len(prefix) + 1 :]] = {
                "dtype": "video",
                "shape": list(value.shape[1:]),
                "names": ["height", "width", "channels"],
            }
    return out


def _episode(prefix: str, arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k[len(prefix) + 1 :]: v for k, v in arrays.items() if k.startswith(f"{prefix}/")}


def _initial_state(arrays: Mapping[str, np.ndarray], prefix: str) -> dict[str, list]:
    """The object state the episode of ``prefix`` started from, read back from its own simulator."""
    head = f"initial_state.{prefix}/"
    return {k[len(head) :]: v.tolist() for k, v in arrays.items() if k.startswith(head)}


def assemble(
    config: GenerationConfig, out: Path, staged: Iterator[tuple[SlotResult, dict]]
) -> dict[str, Any]:
    """Write the datasets from the staged slots (each dataset atomically; finished ones are kept).

    Returns:
        ``{dataset name: episodes written}`` and the evaluation seed table.
    """
    from framework.benchmarks.tabletop.tasks import TASKS
    from framework.data.traces import compute_traces, static_cameras, trace_features
    from framework.data.writer import LeRobotV3Writer

    calibration = _robot_calibration(config)
    writers: dict[str, LeRobotV3Writer] = {}
    episodes: dict[str, list[dict]] = {
        ROBOT_SET: [],
        DEMO_SET: [],
        DEMO_PANDA_SET: [],
        EVAL_GR1_SET: [],
        EVAL_PANDA_SET: [],
    }
    pairs: list[list[int]] = []
    own_pairs: list[list[int]] = []
    seeds: list[dict] = []
    robot_types = {ROBOT_SET: "panda", DEMO_PANDA_SET: "panda", EVAL_PANDA_SET: "panda"}
    pending = {name for name in episodes if not (out / name / "meta" / "info.json").is_file()}

    def add(
        name: str, prefix: str, arrays: dict, slot: Slot, seed: int, extra_features: dict | None = None
    ) -> int:
        frames = _episode(prefix, arrays)
        if extra_features:
            frames.update(extra_features)
        spec = TASKS[slot.task]
        record = {"task": slot.task, "split": slot.split, "slot": slot.index, "seed": seed}
        if name != ROBOT_SET:
            record["demo_camera"] = spec.demo_camera
            record["demonstrator"] = "panda" if prefix == "panda_demo" else _demonstrator(slot.task)
        record["initial_state"] = _initial_state(arrays, prefix)
        episodes[name].append(record)
        if name not in pending:
            return len(episodes[name]) - 1
        if name not in writers:
            features = {**_camera_features(prefix, arrays), **_vector_features(prefix, arrays)}
            if extra_features:
                features.update(trace_features(static_cameras(calibration)))
            robot_type = robot_types.get(name, "+".join(sorted({_demonstrator(t) for t in config.tasks})))
            writers[name] = LeRobotV3Writer(
                out / name, config.fps, features, robot_type, vcodec=_codec(config)
            ).__enter__()
        writers[name].add_episode(frames, spec.instruction)
        return len(episodes[name]) - 1

    try:
        for result, arrays in staged:
            if result.seed is None:
                continue
            slot = result.slot
            if slot.split == "train":
                traces = compute_traces(arrays["robot/observation.eef_pos"], calibration)
                robot_index = add(ROBOT_SET, "robot", arrays, slot, result.seed, traces)
                demo_index = add(DEMO_SET, "gr1", arrays, slot, result.seed)
                pairs.append([demo_index, robot_index])
                own_pairs.append([add(DEMO_PANDA_SET, "panda_demo", arrays, slot, result.seed), robot_index])
            else:
                gr1 = add(EVAL_GR1_SET, "gr1", arrays, slot, result.seed)
                panda = add(EVAL_PANDA_SET, "panda_demo", arrays, slot, result.seed)
                seeds.append(
                    {
                        "task": slot.task,
                        "split": eval_split(config, slot.task),
                        "instruction": TASKS[slot.task].instruction,
                        "index": slot.index,
                        "seed": result.seed,
                        "demo_camera": TASKS[slot.task].demo_camera,
                        "demos": {"gr1": gr1, "panda": panda},
                        "initial_state": _initial_state(arrays, "panda_demo"),
                    }
                )
        for name, writer in writers.items():
            meta = {"benchmark": "tabletop", "generation": config.to_json(), "episodes": episodes[name]}
            writer.write_meta_json("benchmark.json", meta)
            if name == ROBOT_SET:
                writer.write_meta_json("cameras.json", {k: c.to_json() for k, c in calibration.items()})
            if name in (DEMO_SET, DEMO_PANDA_SET):
                linked = pairs if name == DEMO_SET else own_pairs
                writer.write_meta_json("pairing.json", {"paired_with": ROBOT_SET, "pairs": linked})
            writer.finalize()
    except BaseException:
        for writer in writers.values():
            writer.abort()
        raise
    _write_json(out / SEEDS_FILE, {"benchmark": "tabletop", "generation": config.to_json(), "seeds": seeds})
    return {"episodes": {name: len(records) for name, records in episodes.items()}, "seeds": len(seeds)}


def _demonstrator(task: str) -> str:
    """The cross-embodiment demonstrator of ``task``: the GR1, or the substitute arm its spec names."""
    from framework.benchmarks.tabletop.tasks import TASKS

    return (TASKS[task].demo_robot or "gr1").lower()


def _codec(config: GenerationConfig) -> str:
    from framework.data.video import SVTAV1_MIN_WIDTH

    if config.vcodec in ("libsvtav1", "av1") and config.image_size < SVTAV1_MIN_WIDTH:
        return "h264"
    return config.vcodec


def _robot_calibration(config: GenerationConfig) -> dict[str, Any]:
    """Calibration of the robot dataset's cameras, keyed by feature key (the static ones carry traces)."""
    from framework.benchmarks.tabletop.env import TabletopEnv

    env = TabletopEnv(config.tasks[0], robot="panda", cameras=ROBOT_CAMERAS, image_size=config.image_size)
    try:
        env.reset(seed=0)
        calibration = env.calibration()
    finally:
        env.close()
    return {
        f"observation.images.{cam}": dataclasses.replace(cal, key=f"observation.images.{cam}")
        for cam, cal in calibration.items()
    }


def _write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2) + "\n")


# --------------------------------------------------------------------------------------------- entry


# every setting's default: what an older manifest without the setting had, and what the CLI flags default to
DEFAULT_SETTINGS = {
    f.name: f.default for f in dataclasses.fields(GenerationConfig) if f.default is not dataclasses.MISSING
}


def _check_manifest(config: GenerationConfig, out: Path) -> dict | None:
    """The existing manifest (a finished generation) or None; an error if ``out`` holds another one."""
    for path in (out / MANIFEST, out / STAGING / MANIFEST):
        if not path.is_file():
            continue
        try:
            existing = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"{path}: not valid JSON ({exc}); delete {out} to start over") from exc
        # a setting added after a benchmark was generated is absent from its manifest: it had the default
        previous = {**DEFAULT_SETTINGS, **existing.get("generation", {})}
        changed = sorted(k for k, v in config.to_json().items() if previous.get(k) != v)
        if changed:
            raise InvalidInputError(
                f"{path}: {out} was generated with other settings ({', '.join(changed)} differ: "
                + ", ".join(f"{k}={previous.get(k)!r}" for k in changed)
                + "); use another --out or the same settings to resume"
            )
        return existing if path.parent == out else None
    return None


def generate(
    config: GenerationConfig, out: str | Path, workers: int = 1, progress: bool = True
) -> dict[str, Any]:
    """Generate (or resume, or report) the benchmark datasets under ``out``.

    Args:
        config: What to generate.
        out: Output directory.
        workers: Parallel processes for the episodes (rendering dominates; 2 processes give about 1.5x).
        progress: Show a progress bar.

    Returns:
        The manifest (also written to ``out/benchmark.json``): settings, dataset paths and episode counts,
        expert success counts per task and embodiment, throughput.
    """
    from tqdm.auto import tqdm

    out = Path(out)
    if workers < 1:
        raise InvalidInputError(f"--workers: must be >= 1, got {workers}")
    finished = _check_manifest(config, out)
    if finished is not None:
        missing = missing_eval_slots(config, out, finished)
        if not missing:
            log.info("%s: already generated; nothing to do", out)
            return finished
        log.warning(
            "%s: %d evaluation seed(s) missing (%s...; generated before every task got evaluation seeds): "
            "making the evaluation part again, the training episodes are kept",
            out,
            len(missing),
            missing[0].name,
        )
        return _remake_eval(config, out, finished, workers, progress)
    (out / STAGING).mkdir(parents=True, exist_ok=True)
    _write_json(out / STAGING / MANIFEST, {"generation": config.to_json()})
    every = slots(config)
    todo = [slot for slot in every if not _staged_path(out, slot).is_file()]
    started = time.perf_counter()
    bar = tqdm(
        total=len(every),
        initial=len(every) - len(todo),
        desc="tabletop episodes",
        unit="slot",
        disable=not progress,
    )
    with bar:
        run_slots(config, out, todo, workers, lambda result: bar.update(1))
    elapsed = time.perf_counter() - started
    results: list[SlotResult] = []
    written = assemble(config, out, _all_staged(out, every, results))
    manifest = {
        "benchmark": "tabletop",
        "generation": config.to_json(),
        "datasets": {
            "robot": ROBOT_SET,
            "demos_gr1": DEMO_SET,
            "demos_panda": DEMO_PANDA_SET,
            "eval_demos_gr1": EVAL_GR1_SET,
            "eval_demos_panda": EVAL_PANDA_SET,
            "eval_seeds": SEEDS_FILE,
        },
        "episodes": written["episodes"],
        "eval_seeds": written["seeds"],
        "experts": expert_counts(results),
        "failed_slots": [r.slot.name for r in results if r.seed is None],
        "throughput": {
            "workers": workers,
            "slots_made": len(todo),
            "seconds": round(elapsed, 2),
            "slots_per_minute": round(60 * len(todo) / elapsed, 2) if todo and elapsed > 0 else None,
        },
    }
    _write_json(out / MANIFEST, manifest)
    shutil.rmtree(out / STAGING, ignore_errors=True)
    return manifest


def missing_eval_slots(config: GenerationConfig, out: Path, manifest: Mapping[str, Any]) -> list[Slot]:
    """Evaluation slots of ``config`` that a finished generation at ``out`` has no seed for.

    Slots given up at generation (``failed_slots`` of the manifest) are not missing. A benchmark generated
    before held-out seeds of the seen tasks existed lacks those.
    """
    path = out / SEEDS_FILE
    try:
        seeds = json.loads(path.read_text()).get("seeds", []) if path.is_file() else []
    except json.JSONDecodeError as exc:
        raise InvalidInputError(
            f"{path}: not valid JSON ({exc}); delete {out / EVAL_DIR} to remake it"
        ) from exc
    have = {(s.get("task"), s.get("index")) for s in seeds if isinstance(s, dict)}
    given_up = set(manifest.get("failed_slots", []))
    return [
        slot
        for slot in slots(config)
        if slot.split == "eval" and (slot.task, slot.index) not in have and slot.name not in given_up
    ]


def _remake_eval(
    config: GenerationConfig, out: Path, manifest: dict[str, Any], workers: int, progress: bool
) -> dict[str, Any]:
    """Make every evaluation slot of ``config`` again and replace ``out/eval`` (training sets untouched).

    The evaluation slots are deterministic, so the seeds already there come back unchanged (same seed,
    same initial state, same demo frames) beside the missing ones. The old ``eval/`` is moved aside first
    and removed at the end; a killed run resumes from the staged slots.
    """
    from tqdm.auto import tqdm

    previous = out / f".{EVAL_DIR}_previous"
    if (out / EVAL_DIR).exists() and not previous.exists():
        (out / EVAL_DIR).rename(previous)  # from now on eval/ only holds datasets of this remake
    (out / STAGING).mkdir(parents=True, exist_ok=True)
    _write_json(out / STAGING / MANIFEST, {"generation": config.to_json()})
    every = [slot for slot in slots(config) if slot.split == "eval"]
    todo = [slot for slot in every if not _staged_path(out, slot).is_file()]
    started = time.perf_counter()
    with tqdm(
        total=len(every), initial=len(every) - len(todo), desc="evaluation seeds", disable=not progress
    ) as bar:
        run_slots(config, out, todo, workers, lambda result: bar.update(1))
    elapsed = time.perf_counter() - started
    results: list[SlotResult] = []
    written = assemble(config, out, _all_staged(out, every, results))
    manifest = dict(manifest)
    manifest["episodes"] = {
        **manifest.get("episodes", {}),
        EVAL_GR1_SET: written["episodes"][EVAL_GR1_SET],
        EVAL_PANDA_SET: written["episodes"][EVAL_PANDA_SET],
    }
    manifest["eval_seeds"] = written["seeds"]
    kept = [name for name in manifest.get("failed_slots", []) if "-eval-" not in name]
    manifest["failed_slots"] = kept + [r.slot.name for r in results if r.seed is None]
    manifest["eval_remade"] = {  # the experts' counts above are those of the original generation
        "slots_made": len(todo),
        "seconds": round(elapsed, 2),
        "experts": expert_counts(results),
    }
    _write_json(out / MANIFEST, manifest)
    shutil.rmtree(previous, ignore_errors=True)
    shutil.rmtree(out / STAGING, ignore_errors=True)
    return manifest


def expert_counts(results: Sequence[SlotResult]) -> dict[str, dict[str, Any]]:
    """``{task: {"panda": {"trials", "successes"}, "demo": {...}, "demonstrator": name, "retries": n}}``.

    ``retries``: candidate seeds tried beyond the first, over the task's slots (a seed is retried when either
    expert fails it; ``dcvla benchmark experts`` measures the experts themselves).
    """
    out: dict[str, dict[str, Any]] = {}
    for result in results:
        per_task = out.setdefault(
            result.slot.task, {"demonstrator": _demonstrator(result.slot.task), "retries": 0}
        )
        per_task["retries"] += max(0, result.trials.get("panda", 0) - 1)
        for robot, trials in result.trials.items():
            counts = per_task.setdefault(robot, {"trials": 0, "successes": 0})
            counts["trials"] += trials
            counts["successes"] += result.successes.get(robot, 0)
    return out
