"""Typed schema of an experiment file.

An experiment file is YAML with the top-level keys of :class:`ExperimentConfig`, plus two keys that the
loader consumes before validation: ``base:`` (one parent file whose values this file overrides) and
``grid:`` (axes that expand the file into several runs). ``backbone.type``, ``method.type`` and
``data.benchmark.type`` select a registered config class, whose own fields are validated next.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, SerializeAsAny, field_validator, model_validator

from framework.core.benchmark import BenchmarkConfig
from framework.core.config import RegisteredConfig, StrictModel
from framework.data.synthetic.config import SyntheticDataConfig


class DataConfig(StrictModel):
    """Where the training episodes come from and how samples are built."""

    @property
    def same_embodiment_demos(self) -> bool:
        """Whether the demos are the robot's own episodes (``benchmark.demos: same``, or no demo dataset)."""
        if self.benchmark is not None:
            return self.benchmark.demos == "same"
        return self.demo_dataset is None or self.demo_dataset == self.dataset

    dataset: str | None = None  # LeRobot v3.0 dataset root of the policy embodiment (None: the benchmark's)
    demo_dataset: str | None = None  # paired demonstration videos (None: the benchmark's, else `dataset`)
    synthetic: SyntheticDataConfig | None = None  # generate `dataset` (and its demos) if it is missing
    # the benchmark the data belongs to (`type:` selects a registered one): it makes the data when missing
    # and gives `dcvla eval` its evaluation episodes and environment (None: a dataset of no benchmark)
    benchmark: SerializeAsAny[BenchmarkConfig] | None = None
    cameras: list[str] | None = None  # image feature keys fed to the VLM, in order (None: all, sorted)
    # per-task demo camera {task name or instruction: camera key of the demo dataset} (paper §4: the view
    # that best shows the task); unmapped tasks read the method's demo camera, else the demo dataset's first.
    # Used by training, dcvla eval, dcvla serve, the MCAP export and the benches (docs/robocasa.md)
    demo_cameras: dict[str, str] = Field(default_factory=dict)
    state_key: str = "observation.state"  # proprioceptive state feature
    action_key: str = "action"  # action feature
    episodes: list[int] | None = None  # restrict training to these episode indices (None: all)
    embodiment_id: int = Field(31, ge=0, lt=32)  # action-expert projector slot (GR00T: new_embodiment=31)
    normalization: Literal["min_max", "mean_std", "identity"] = "min_max"  # state/action normalization
    cache_demo_features: bool = True  # encode each demo once with a frozen encoder and cache the features
    demo_cache_dir: str | None = None  # feature cache root (None: $DCVLA_CACHE_DIR or ~/.cache/dcvla/...)
    num_workers: int = Field(2, ge=0)  # DataLoader worker processes (0: load in the main process)
    prefetch_factor: int = Field(2, ge=1)  # batches prefetched per worker

    @model_validator(mode="after")
    def _one_generator(self) -> DataConfig:
        if self.dataset is None:
            raise ValueError("dataset: required unless data.benchmark generates the benchmark")
        if self.synthetic is not None and self.benchmark is not None:
            raise ValueError("set at most one of data.synthetic and data.benchmark (both generate `dataset`)")
        for key, camera in self.demo_cameras.items():
            if not key.strip() or not camera.strip():
                expected = "{task name or instruction: camera key}"
                raise ValueError(f"demo_cameras: expected {expected}, got {key!r}: {camera!r}")
        return self


class TrainConfig(StrictModel):
    """Optimization and bookkeeping. Defaults are the paper's appendix values (full scale)."""

    steps: int = Field(50_000, ge=1)  # optimizer steps
    batch_size: int = Field(128, ge=1)  # global batch size (split over processes)
    lr: float = Field(1e-4, gt=0)  # peak learning rate
    betas: list[float] = Field(default_factory=lambda: [0.95, 0.999], min_length=2, max_length=2)  # AdamW
    eps: float = Field(1e-8, gt=0)  # AdamW epsilon
    weight_decay: float = Field(1e-5, ge=0)  # AdamW decoupled weight decay
    warmup_steps: int = Field(2_500, ge=0)  # linear warmup from 0 to `lr`
    scheduler: Literal["cosine", "constant"] = "cosine"  # decay after warmup (cosine to 0 at `steps`)
    grad_clip: float | None = Field(1.0, gt=0)  # max global grad norm (None: no clipping)
    # bf16 autocast; "auto": bf16 where the device multiplies bf16 natively (bf16 CUDA GPUs, CPUs with AMX
    # or AVX512-BF16), fp32 elsewhere (an AVX2-only CPU emulates bf16 ~10-30x slower; training/precision.py)
    mixed_precision: Literal["no", "bf16", "auto"] = "no"
    seed: int = 0  # seeds model init, data order and flow-matching noise
    log_every: int = Field(10, ge=1)  # steps between metrics-log lines
    checkpoint_every: int = Field(1_000, ge=1)  # steps between checkpoints (the last step always saves)
    keep_checkpoints: int = Field(2, ge=1)  # newest checkpoint_every checkpoints kept (docs/training.md)
    device: Literal["auto", "cpu", "cuda"] = "auto"  # accelerate picks the device for "auto"
    # experiment trackers of this run's training, `dcvla eval` and nothing else (docs/training.md,
    # "Experiment tracking"): jsonl (RUN_DIR/metrics.jsonl, the source of truth; always on, added first
    # when left out), tensorboard (RUN_DIR/tensorboard), wandb (RUN_DIR/wandb; offline without an API key);
    # tensorboard and wandb need `pip install dcvla[track]`. Changing it does not change the trained model
    loggers: list[Literal["jsonl", "tensorboard", "wandb"]] = Field(default_factory=lambda: ["jsonl"])

    @model_validator(mode="after")
    def _warmup(self) -> TrainConfig:
        if self.warmup_steps > self.steps:
            raise ValueError(f"warmup_steps ({self.warmup_steps}) must be <= steps ({self.steps})")
        return self

    @field_validator("loggers")
    @classmethod
    def _jsonl_first(cls, loggers: list[str]) -> list[str]:
        """``loggers`` without repeats, with jsonl (the metrics file every tool here reads) first."""
        repeated = sorted({name for name in loggers if loggers.count(name) > 1})
        if repeated:
            raise ValueError(f"{', '.join(repeated)} listed more than once (got {loggers})")
        return ["jsonl", *(name for name in loggers if name != "jsonl")]


class EvalConfig(StrictModel):
    """How ``dcvla eval`` (and ``dcvla run``) roll a trained run out on the benchmark's evaluation seeds.

    Each episode is conditioned on its seed's paired demo (the tabletop generator writes a GR1 and a Panda
    demo per evaluation seed, ``<benchmark>/eval``); the policy plans H-step chunks and executes the first
    ``executed_steps`` of each before planning again.
    """

    demos: Literal["cross", "same"] | None = None  # conditioning demos (None: data.benchmark.demos)
    # which seeds: "seen" (held-out initial states of the training tasks), "unseen" (tasks never trained
    # on) or "all"
    split: Literal["seen", "unseen", "all"] = "all"
    tasks: list[str] | None = None  # evaluation tasks (None: every task with evaluation seeds of `split`)
    episodes: int | None = Field(None, ge=1)  # evaluation seeds per task (None: every generated seed)
    executed_steps: int = Field(8, ge=1)  # actions of each chunk executed before re-planning (<= H)
    max_steps: int | None = Field(None, ge=1)  # step limit of every episode (None: each task's own limit)
    workers: int = Field(1, ge=1)  # environment processes (policy inference is batched across them)
    videos_per_task: int = Field(0, ge=0)  # rollout videos (mp4) of each task's first episodes
    draw_traces: bool = True  # draw the method's predicted traces in the videos (methods that predict any)
    seed: int = 0  # seed of the policy's sampling noise
    device: Literal["auto", "cpu", "cuda"] = "auto"  # where the policy runs (auto: cuda when available)


class TableConfig(StrictModel):
    """How ``dcvla table`` arranges a grid's evaluation results (the paper's Tables 1-3).

    ``kind: main``: rows are the points of the ``rows`` axis, columns the crossed points of ``columns``
    (Table 1: method x split x demos); a cell is the success rate over the split's evaluation tasks.
    ``kind: ablation``: one success column, averaged over the ``average`` axes (Table 2).
    ``kind: per_task``: rows are tasks (with their TIR), columns the ``rows`` axis points (Table 3).
    """

    kind: Literal["main", "ablation", "per_task"]  # table shape (Table 1 / 2 / 3)
    rows: str  # grid axis whose points are the methods / ablation rows
    columns: list[str] = Field(default_factory=list)  # grid axes crossed into columns (kind main)
    average: list[str] = Field(default_factory=list)  # grid axes pooled into one number (kind ablation)
    labels: dict[str, str] = Field(default_factory=dict)  # display names of axis labels
    ours: str | None = None  # rows label of the proposed method (per-task gain vs TIR; marked in plots)
    title: str = ""  # table caption


class ExperimentConfig(StrictModel):
    """One fully resolved run: what to train, on which data, how."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-/]+$")  # run name (prefix of grid runs)
    description: str = ""  # free text shown by `dcvla validate`
    output_dir: str = "outputs"  # root of run directories (relative to the current directory)
    backbone: SerializeAsAny[RegisteredConfig]  # `type:` selects a registered backbone config
    method: SerializeAsAny[RegisteredConfig]  # `type:` selects a registered method config
    data: DataConfig
    train: TrainConfig = Field(default_factory=TrainConfig)
    eval: EvalConfig = Field(default_factory=EvalConfig)  # evaluation of the trained policy
    table: TableConfig | None = None  # how `dcvla table` arranges this file's grid (None: a flat list)
    # run although a full-size frozen encoder (V-JEPA 2 ViT-L, LAPA LAQ, UniSkill ISD) has no weights
    # (`dcvla run` refuses such runs otherwise: their frozen features are random and never trained)
    allow_random_frozen: bool = False

    @model_validator(mode="after")
    def _method_for_data(self) -> ExperimentConfig:
        resolve = getattr(self.method, "resolve_for", None)
        resolved = resolve(self.data) if resolve is not None else self.method
        return self if resolved is self.method else self.model_copy(update={"method": resolved})

    @model_validator(mode="before")
    @classmethod
    def _derived_paths(cls, raw: Any) -> Any:
        """Fill ``data.dataset``, ``data.demo_dataset`` and ``eval.demos`` from ``data.benchmark``.

        ``data.benchmark`` is a config instance here (the loader resolves its ``type:``).
        """
        if not isinstance(raw, dict):
            return raw
        raw = dict(raw)
        data = raw.get("data")
        if isinstance(data, DataConfig):  # field by field: a dump would lose the benchmark config's class
            data = {key: getattr(data, key) for key in DataConfig.model_fields}
        if not isinstance(data, dict):
            return raw
        data = dict(data)
        raw["data"] = data
        spec = data.get("benchmark")
        if not isinstance(spec, BenchmarkConfig):
            return raw  # none, or reported with its key path by the normal validation
        if data.get("dataset") is None:
            data["dataset"] = spec.training_datasets(spec.default_root(raw.get("output_dir", "outputs")))[0]
        if data.get("demo_dataset") is None:
            data["demo_dataset"] = spec.training_datasets(spec.root_of(str(data["dataset"])))[1]
        evaluation = raw.get("eval")
        evaluation = evaluation.model_dump() if isinstance(evaluation, EvalConfig) else dict(evaluation or {})
        if evaluation.get("demos") is None:
            evaluation["demos"] = spec.demos
        raw["eval"] = evaluation
        return raw
