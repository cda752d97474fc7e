"""The method plugin API.

A method is two classes in its own folder (``methods/<name>/``, or a third-party package):

* ``<Name>Config(MethodConfig)``: a strict pydantic model registered with ``@METHODS.register("<name>")``;
  its fields are the method's hyperparameters *and* its ablation switches. ``build(backbone)`` creates
  the method (import heavy modules inside ``build`` so that validating experiment files stays fast).
* ``<Name>Method(Method)``: an ``nn.Module`` that contributes to the shared backbone through the three
  hooks of :mod:`framework.core.hooks` and never subclasses or edits the backbone.

The policy (:class:`framework.policy.Policy`) calls, per training step::

    hooks = method.hook_inputs(batch)                 # video / query tokens
    vl = backbone.encode(images, instructions, hooks) # one VLM pass
    loss = L_act(vl) + sum(w * l for l in method.auxiliary_losses(batch, vl, hooks, shard))

and at inference only ``hook_inputs`` (with ``training=False``) before sampling actions.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import torch
from torch import nn

from framework.core.config import RegisteredConfig
from framework.core.hooks import BackboneOutput, HookInputs
from framework.core.shard import WHOLE_BATCH, BatchShard

if TYPE_CHECKING:
    from framework.config.schema import DataConfig
    from framework.core.backbone import Backbone


@dataclass(frozen=True)
class ExtraFeature:
    """A dataset feature a method needs at offsets from the current frame.

    The sample then holds ``name`` with shape ``(len(offsets), *feature_shape)`` and ``name + "_is_pad"``
    ``(len(offsets),)`` bool, True where ``t + offset`` falls past the episode end (the value there is the
    episode's last frame).
    """

    feature: str  # dataset feature key, e.g. "observation.eef_pos"
    offsets: tuple[int, ...]  # frame offsets from t, e.g. (5, 10, 15, 20, 25)
    name: str  # key of the values in the batch
    normalize: bool = (
        False  # normalize with the dataset statistics (min-max / mean-std as data.normalization)
    )


@dataclass(frozen=True)
class DemoVideo:
    """The paired demonstration video a method conditions on."""

    num_frames: int  # frames sampled uniformly over the demo episode
    image_size: int | None = None  # square resize in the loader (None: the dataset's resolution)
    camera: str | None = None  # demo camera key (None: the demo dataset's first camera)


@dataclass(frozen=True)
class DemoFramePair:
    """Two demo frames at indices mapped from the sample's step ``t`` (batch key ``demo_pair``).

    ``j = round(t / (L_robot - 1) * (L_demo - 1))`` (``mapping="progress"``) or ``j = min(t, L_demo - 1)``
    (``"raw"``); the pair is ``(j, min(j + interval, L_demo - 1))`` with the interval in demo frames
    (see :func:`framework.data.samples.demo_pair_indices`). The batch then holds ``demo_pair``
    ``(B, 2, 3, h, w)`` uint8.
    """

    interval: int  # k, demo frames between the two frames of the pair
    mapping: Literal["progress", "raw"] = "progress"  # how t maps to the demo index j
    image_size: int | None = None  # square resize in the loader (None: the dataset's resolution)
    camera: str | None = None  # demo camera key (None: the demo dataset's first camera)


@dataclass(frozen=True)
class FramePairLabels:
    """Per-frame labels of every robot episode from a frozen labeller of frame pairs, computed once.

    For robot episode ``e`` of ``T`` frames the data pipeline computes, before training, the table
    ``labels[t] = labeller(o_t, o_{min(t + offset, T - 1)})`` for every ``t`` in ``[0, T)`` (past the
    episode end the second frame is clamped to the last one, as for :class:`ExtraFeature`), with the
    labeller of :meth:`Method.frame_labeller`. With ``data.cache_demo_features`` the tables are cached on
    disk next to the demo features (keyed by the labeller's ``cache_key()``, ``camera``, ``offset`` and
    ``image_size``), else kept in memory for the run. A sample then holds row ``t``: ``name``
    ``label_shape`` float32 (the table is stored in float32, so values are exact) and ``name + "_is_pad"``
    a bool scalar, True where ``t + offset >= T``. No frame is decoded and the labeller never runs
    during training. List both keys in ``DataRequirements.training_only`` when inference lacks them.
    """

    name: str  # batch key of the labels
    offset: int  # frames between the pair's two frames (>= 0)
    camera: str | None = None  # robot camera (None: the first of data.cameras)
    image_size: int | None = None  # square resize before the labeller (None: the dataset's resolution)
    batch_size: int = 64  # frame pairs per labeller call while precomputing


@dataclass(frozen=True)
class DataRequirements:
    """What a method needs from the data pipeline beyond images, state, actions and instruction."""

    extra: tuple[ExtraFeature, ...] = ()  # per-frame features at offsets
    demo: DemoVideo | None = None  # the paired demo video (None: the method uses no demo)
    # the robot episode's own video, training only: batch key ``robot_frames`` (B, T, 3, h, w) uint8, or
    # ``robot_features`` (B, N, C) when the method has a cacheable demo encoder (the same encoder and cache
    # as the demo); ``camera`` None is the first of ``data.cameras``. None: not needed. List the keys in
    # ``training_only``: inference never has them.
    robot_video: DemoVideo | None = None
    demo_pair: DemoFramePair | None = None  # two demo frames at indices mapped from t (None: not needed)
    # per-frame labels of frame pairs, precomputed once per dataset (see FramePairLabels)
    frame_labels: tuple[FramePairLabels, ...] = ()
    training_only: tuple[str, ...] = field(default=())  # batch keys used only by auxiliary losses


class MethodConfig(RegisteredConfig):
    """Base of every method config (the registered unit of a method plugin).

    ``tiny_overrides`` are field values that make the method small enough for the contract tests
    (``tests/methods/test_method_contract.py``) on a CPU with the ``tiny`` backbone, e.g. a tiny demo
    encoder instead of a ViT-L; they never apply outside tests.
    """

    tiny_overrides: ClassVar[dict[str, Any]] = {}

    @abstractmethod
    def build(self, backbone: Backbone) -> Method:
        """Create the method for ``backbone`` (its ``hidden_size`` is the width of hook tokens)."""

    def random_frozen_encoders(self) -> list[str]:
        """The full-size frozen networks this config builds without weights (default: none).

        Each entry names the field that takes the weights and the network, e.g.
        ``"encoder_pretrained (V-JEPA 2 ViT-L)"``. ``dcvla run`` refuses a run with any unless the
        experiment sets ``allow_random_frozen: true``; tiny / small presets (tests) are never listed.
        """
        return []

    def resolve_for(self, data: DataConfig) -> MethodConfig:
        """This config with its data-dependent ``None`` defaults filled in (default: unchanged).

        Called once when the experiment config is validated, so the resolved values are what the run
        directory's ``config.yaml`` records (e.g. Vid2Robot drops VVCL for same-embodiment demos).
        """
        return self


class Method(nn.Module, ABC):
    """Base of every method: contributes hook inputs and auxiliary losses to the shared backbone.

    Subclasses set ``config_class`` (checked when the class is defined) and implement
    :meth:`hook_inputs`. Modules only needed for auxiliary losses (trace decoders, contrastive heads)
    are listed in ``training_only_modules``: they are never called at inference.

    Args:
        config: The method's validated config.
        backbone: The backbone the method contributes to (read its dimensions; do not store it as a
            submodule: the policy owns it).
    """

    config_class: ClassVar[type[MethodConfig]]
    training_only_modules: ClassVar[tuple[str, ...]] = ()
    # old state-dict key prefix -> new prefix (relative to the method) of a renamed submodule, so that the
    # checkpoints written before the rename still load, e.g. {"resampler.": "demo_tokens.resampler."}
    checkpoint_renames: ClassVar[dict[str, str]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if ABC in cls.__bases__:
            return
        config_class = cls.__dict__.get("config_class") or getattr(cls, "config_class", None)
        if not (isinstance(config_class, type) and issubclass(config_class, MethodConfig)):
            raise TypeError(f"{cls.__qualname__} must set `config_class` to its MethodConfig subclass")
        parameters = inspect.signature(cls.auxiliary_losses).parameters
        if "shard" not in parameters and not any(p.kind is p.VAR_KEYWORD for p in parameters.values()):
            raise TypeError(
                f"{cls.__qualname__}.auxiliary_losses must accept `shard` (this process's rows of the global "
                "batch): def auxiliary_losses(self, batch, vl, hooks, shard=WHOLE_BATCH)"
            )

    def __init__(self, config: MethodConfig, backbone: Backbone) -> None:
        super().__init__()
        self.config = config
        self.hidden_size = backbone.hidden_size
        if self.checkpoint_renames:
            self.register_load_state_dict_pre_hook(_rename_checkpoint_keys)

    def data_requirements(self) -> DataRequirements:
        """Extra batch keys this method reads (default: none)."""
        return DataRequirements()

    @abstractmethod
    def hook_inputs(self, batch: dict[str, Any], training: bool) -> HookInputs:
        """Video and query tokens for this batch.

        Args:
            batch: The collated batch (see :class:`framework.data.samples.TrainingSamples`); images
                ``(B, V, 3, H, W)`` uint8, ``state`` ``(B, S)``, plus the keys of :meth:`data_requirements`.
            training: False at inference, where training-only keys are absent.

        Returns:
            Tokens of width ``self.hidden_size``; empty :class:`HookInputs` for none.
        """

    def cacheable_demo_encoder(self) -> nn.Module | None:
        """A frozen demo encoder whose outputs may be cached on disk, or None (default).

        When a method returns one (an ``nn.Module`` mapping ``demo_frames`` ``(B, T, 3, H, W)`` uint8 to
        features ``(B, N, C)``, with a ``cache_key()`` method), the data pipeline encodes every demo once,
        stores the features in the demo-feature cache and gives batches ``demo_features`` ``(B, N, C)``
        instead of ``demo_frames``. :meth:`hook_inputs` must accept either key. A requested robot video
        (``DataRequirements.robot_video``) is encoded and cached the same way: ``robot_features`` instead
        of ``robot_frames``.
        """
        return None

    def frame_labeller(self, name: str) -> nn.Module:
        """The frozen labeller of the :class:`FramePairLabels` request ``name`` (no default).

        An ``nn.Module`` mapping two uint8 frame batches ``(B, 3, h, w)`` (``o_t`` and the frame
        ``offset`` later) to float labels ``(B, *label_shape)``, with a ``cache_key()`` that changes with
        its weights and configuration (the data pipeline folds in the camera, offset and image size).
        """
        raise NotImplementedError(f"{type(self).__name__} requests frame labels {name!r} but has no labeller")

    def prepare_demo(self, demo_frames: torch.Tensor) -> dict[str, torch.Tensor]:
        """Batch entries derived once per demonstration and reused at every control step of an episode.

        Args:
            demo_frames: ``(B, T, 3, H, W)`` uint8 demo video.

        Returns:
            Entries merged into each step's batch; by default the frames themselves (``demo_frames``), or
            ``demo_features`` when the method has a :meth:`cacheable_demo_encoder`.
        """
        encoder = self.cacheable_demo_encoder()
        if encoder is None:
            return {"demo_frames": demo_frames}
        with torch.no_grad():
            return self.prepare_demo_features(encoder(demo_frames))

    def prepare_demo_features(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-demo batch entries from frozen-encoder features, once per episode at inference.

        Called by :meth:`prepare_demo` and, when the features come from the demo-feature cache, by
        :meth:`framework.inference.BatchedPolicy.start`, always in eval mode without gradients. Methods whose
        video tokens depend on the demo alone override it to compute them here, once per episode instead
        of at every chunk (:data:`framework.core.keys.DEMO_VIDEO_TOKENS`); :meth:`hook_inputs` then reads
        them when not training.

        Args:
            features: ``(B, N, C)`` output of :meth:`cacheable_demo_encoder`.

        Returns:
            Entries merged into each step's batch (default: ``demo_features`` only).
        """
        return {"demo_features": features}

    def auxiliary_losses(
        self, batch: dict[str, Any], vl: BackboneOutput, hooks: HookInputs, shard: BatchShard = WHOLE_BATCH
    ) -> dict[str, torch.Tensor]:
        """Named scalar auxiliary losses (unweighted) computed from the VLM pass (default: none).

        Under data parallelism each process holds ``shard``'s rows of the global batch and DDP averages
        the processes' gradients: a loss that is a mean over samples is right as this process's mean; a
        loss over pairs of samples (contrastive) takes its pairs from the global batch with
        :meth:`~framework.core.shard.BatchShard.gather` (see Vid2Robot's).

        Args:
            batch: The training batch (this process's ``b`` rows).
            vl: Its backbone output.
            hooks: What :meth:`hook_inputs` returned for this batch (its ``context`` carries values
                computed there, so that nothing is stored on the module between the two calls).
            shard: This process's rows of the global batch (:class:`~framework.core.shard.BatchShard`;
                the whole batch with one process).
        """
        return {}

    def loss_weights(self) -> dict[str, float]:
        """Weight of each auxiliary loss in ``L_total = L_act + sum(w_i * L_i)`` (missing names: 1.0)."""
        return {}

    def predict_traces(self, batch: dict[str, Any], vl: BackboneOutput) -> dict[str, torch.Tensor] | None:
        """Predicted 2-D end-effector traces per static camera, for opt-in visualization only (default: None).

        Never called by training or by action sampling; rollouts call it when asked to draw traces
        (``eval.draw_traces``), so methods may run training-only modules here.

        Args:
            batch: The inference batch of this VLM pass.
            vl: Its backbone output.

        Returns:
            ``{camera short name: (B, N, 2)}`` normalized image coordinates ``(u, v)`` in ``[0, 1]`` of the
            stored upright image (NaN where the method predicts the point is not visible), or None when the
            method predicts no 2-D traces.
        """
        return None


def _rename_checkpoint_keys(module: Method, state_dict: dict[str, Any], prefix: str, *_: Any) -> None:
    """Load-state-dict pre-hook: rewrite the keys of ``module.checkpoint_renames`` to their new names.

    Keys already under a new name are left as they are; an old key whose new name is also present is
    dropped (the new one wins).
    """
    for key in [k for k in state_dict if k.startswith(prefix)]:
        local = key[len(prefix) :]
        for old, new in module.checkpoint_renames.items():
            if local.startswith(old) and not local.startswith(new):
                value = state_dict.pop(key)
                state_dict.setdefault(prefix + new + local[len(old) :], value)
                break
