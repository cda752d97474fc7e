"""Inference for rollouts: the demo is prepared once per episode, the VLM runs once per chunk.

:class:`BatchedPolicy` serves many episodes at once (evaluation workers, policy-server clients): each
episode is an :class:`EpisodeSession` (instruction, prepared demo, step counter) and one
:meth:`BatchedPolicy.predict` call plans a chunk for several sessions in one forward pass.
:class:`PolicyRunner` is the one-episode view of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from framework.core.keys import EMBODIMENT_ID, FRAME_INDEX, IMAGES, INSTRUCTION, STATE
from framework.data.normalize import Normalizer
from framework.policy import Policy


@dataclass
class EpisodeSession:
    """One episode being served.

    Attributes:
        instruction: The language instruction.
        demo: Batch entries derived once from the demonstration, each with a leading batch dim of 1
            (:meth:`framework.core.method.Method.prepare_demo`; empty for methods that use no demo).
        step: Episode step ``t`` of the next observation (advanced by every prediction).
        episode_length: Expected robot episode length in steps (None: unknown).
        generator: This episode's source of the action expert's initial noise (CPU), so that its actions
            do not depend on which other sessions share a batch.
    """

    instruction: str
    demo: dict[str, torch.Tensor] = field(default_factory=dict)
    step: int = 0
    episode_length: int | None = None
    generator: torch.Generator = field(default_factory=torch.Generator)


def _demo_signature(session: EpisodeSession) -> tuple:
    """Sessions whose demo entries have equal keys and shapes can share a forward pass."""
    return (session.episode_length is None, *sorted((k, tuple(v.shape)) for k, v in session.demo.items()))


class BatchedPolicy:
    """A trained policy serving several episodes, batched.

    Batches carry ``frame_index`` ``(B,)`` int64 (each session's step ``t``: 0 after :meth:`start`, then
    advanced by the executed steps of each chunk) and, when every session of a group knows it,
    ``episode_length`` ``(B,)`` int64 (methods mapping ``t`` to demo progress read it). Sessions whose
    prepared demos differ in shape (e.g. UniSkill's per-demo skill tables of different lengths) are
    predicted in separate forward passes of one call. Each session draws its sampling noise from its own
    generator, so its actions are the same whichever sessions share its batches.

    Args:
        policy: The trained policy (put in eval mode here).
        normalizer: The run's state/action normalizer.
        state_key: Dataset key of the state (its normalizer entry).
        action_key: Dataset key of the actions.
        embodiment_id: Action-expert projector slot.
        device: Where the policy runs.
        seed: Base seed of the sessions' noise (session ``i`` started without its own seed: ``seed + i``).
        demo_cache_dir: Demo-feature cache shared with training (None: encode every demo at start).
    """

    def __init__(
        self,
        policy: Policy,
        normalizer: Normalizer,
        state_key: str,
        action_key: str,
        embodiment_id: int,
        device: torch.device | str = "cpu",
        seed: int = 0,
        demo_cache_dir: Path | None = None,
    ) -> None:
        self.device = torch.device(device)
        self.policy = policy.to(self.device).eval()
        self.demo_cache_dir = demo_cache_dir
        self.normalizer = normalizer
        self.state_key, self.action_key = state_key, action_key
        self.embodiment_id = embodiment_id
        self.seed = seed
        self.sessions_started = 0
        self.meta: dict[str, Any] = {}  # the checkpoint's meta.json (step, cameras, dims) when from a run

    @classmethod
    def from_run(
        cls,
        run_dir: Path,
        device: torch.device | str = "cpu",
        seed: int = 0,
        demo_cache_dir: Path | None = None,
    ) -> BatchedPolicy:
        """Load a run: its latest checkpoint, or the one given (``run_dir/checkpoints/step_XXXXXXXX``).

        Args:
            run_dir: A run directory, or one of its checkpoint directories.
            device: Where the policy runs.
            seed: Base seed of the sessions' noise.
            demo_cache_dir: Demo-feature cache shared with training.

        Returns:
            The policy; ``meta`` holds the checkpoint's metadata plus ``step``, ``checkpoint`` (its path)
            and ``run_name`` (the name in the run's config).
        """
        from framework.config.loader import load_experiment
        from framework.policy import build_policy
        from framework.rundir.checkpoint import load_checkpoint, locate_run_checkpoint

        run_dir, ckpt_dir = locate_run_checkpoint(Path(run_dir))
        (run,) = load_experiment(run_dir / "config.yaml")
        ckpt = load_checkpoint(ckpt_dir, with_training_state=False)
        policy = build_policy(run.config, action_dim=int(ckpt.meta["action_dim"]))
        policy.load_state_dict(ckpt.model)
        meta = ckpt.meta
        batched = cls(
            policy,
            Normalizer.from_dict(meta["normalizer"]),
            meta["state_key"],
            meta["action_key"],
            int(meta["embodiment_id"]),
            device=device,
            seed=seed,
            demo_cache_dir=demo_cache_dir,
        )
        batched.meta = {**meta, "step": ckpt.step, "checkpoint": str(ckpt.path), "run_name": run.name}
        return batched

    @property
    def action_horizon(self) -> int:
        """H, the actions per chunk."""
        return int(self.policy.backbone.config.action_horizon)

    @torch.no_grad()
    def start(
        self,
        instruction: str,
        demo_frames: torch.Tensor | np.ndarray | None = None,
        demo_episode: tuple[Path, int, str] | None = None,
        episode_length: int | None = None,
        seed: int | None = None,
    ) -> EpisodeSession:
        """Start an episode; the demo is encoded here, once, and reused by every chunk.

        Args:
            instruction: The language instruction.
            demo_frames: ``(T, 3, H, W)`` uint8 demonstration (None for methods that use none).
            demo_episode: ``(dataset_root, episode, camera)`` the frames come from; with a
                ``demo_cache_dir`` and a cacheable demo encoder, the features are read from (or written
                to) the cache that training uses.
            episode_length: Expected robot episode length in steps (None: unknown), given to the method as
                ``episode_length``.
            seed: Seed of this episode's noise (None: the policy's seed plus the sessions started before).

        Returns:
            The session to pass to :meth:`predict`.
        """
        seed = self.seed + self.sessions_started if seed is None else int(seed)
        self.sessions_started += 1
        session = EpisodeSession(
            instruction,
            episode_length=None if episode_length is None else int(episode_length),
            generator=torch.Generator().manual_seed(seed),
        )
        if demo_frames is None:
            return session
        frames = torch.as_tensor(demo_frames).unsqueeze(0).to(self.device)
        method = self.policy.method
        encoder = method.cacheable_demo_encoder()
        if encoder is None or demo_episode is None or self.demo_cache_dir is None:
            session.demo = method.prepare_demo(frames)
            return session
        from framework.data.demo_cache import DemoFeatureCache, demo_feature_key

        root, episode, camera = demo_episode
        request = method.data_requirements().demo
        key = demo_feature_key(encoder.cache_key(), camera, request.image_size if request else None)
        features = DemoFeatureCache(self.demo_cache_dir).load_or_compute(
            Path(root), episode, key, lambda: encoder(frames)[0].cpu()
        )
        with torch.no_grad():
            session.demo = method.prepare_demo_features(features.unsqueeze(0).to(self.device))
        return session

    @torch.no_grad()
    def predict(
        self,
        sessions: Sequence[EpisodeSession],
        images: torch.Tensor | np.ndarray,
        states: torch.Tensor | np.ndarray,
        executed: Sequence[int | None] | None = None,
        return_traces: bool = False,
    ) -> np.ndarray | tuple[np.ndarray, list[dict[str, np.ndarray] | None]]:
        """One action chunk per session for its current observation; each session's step then advances.

        Args:
            sessions: ``B`` sessions from :meth:`start` (distinct).
            images: ``(B, V, 3, H, W)`` uint8 camera views, in the training camera order.
            states: ``(B, S)`` raw (unnormalized) states.
            executed: Per session, the actions of this chunk the caller will execute before its next call
                (None: all H); its step advances by it.
            return_traces: Also return each session's predicted 2-D traces
                (:meth:`~framework.core.method.Method.predict_traces`, opt-in visualization; the actions are
                the same either way).

        Returns:
            ``(B, H, A)`` float32 actions in the dataset's units; with ``return_traces`` the pair
            ``(actions, traces)``, ``traces[i]`` being ``{camera: (N, 2)}`` float32 ``(u, v)`` in ``[0, 1]``
            (NaN: predicted invisible) or None for a method that predicts none.
        """
        images = torch.as_tensor(images)
        states = np.asarray(states, dtype=np.float32)
        if (
            images.ndim != 5
            or states.ndim != 2
            or len(images) != len(sessions)
            or len(states) != len(sessions)
        ):
            raise ValueError(
                f"expected images (B, V, 3, H, W) and states (B, S) for B={len(sessions)} sessions, "
                f"got {tuple(images.shape)} and {states.shape}"
            )
        executed = [None] * len(sessions) if executed is None else list(executed)
        groups: dict[tuple, list[int]] = {}
        for i, session in enumerate(sessions):
            groups.setdefault(_demo_signature(session), []).append(i)
        out: list[np.ndarray | None] = [None] * len(sessions)
        traces: list[dict[str, np.ndarray] | None] = [None] * len(sessions)
        for rows in groups.values():
            chunk, group_traces = self._predict_group(
                [sessions[i] for i in rows], images[rows], states[rows], return_traces
            )
            for k, (i, actions) in enumerate(zip(rows, chunk, strict=True)):
                out[i] = actions
                if group_traces is not None:
                    traces[i] = {cam: points[k] for cam, points in group_traces.items()}
        for session, actions, n in zip(sessions, out, executed, strict=True):
            session.step += len(actions) if n is None else int(n)
        return (np.stack(out), traces) if return_traces else np.stack(out)

    def _predict_group(
        self, sessions: list[EpisodeSession], images: torch.Tensor, states: np.ndarray, traces: bool
    ) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
        state_n = self.normalizer.normalize(self.state_key, states)
        batch: dict[str, Any] = {
            IMAGES: images.to(self.device),
            INSTRUCTION: [s.instruction for s in sessions],
            STATE: torch.as_tensor(state_n, dtype=torch.float32).to(self.device),
            EMBODIMENT_ID: torch.full((len(sessions),), self.embodiment_id, device=self.device),
            FRAME_INDEX: torch.tensor([s.step for s in sessions], device=self.device),
        }
        for key in sessions[0].demo:
            batch[key] = torch.cat([s.demo[key] for s in sessions])
        if sessions[0].episode_length is not None:
            batch["episode_length"] = torch.tensor([s.episode_length for s in sessions], device=self.device)
        config = self.policy.backbone.config
        shape = (config.action_horizon, config.max_action_dim)
        noise = torch.stack([torch.randn(shape, generator=s.generator) for s in sessions]).to(self.device)
        predicted = None
        if traces:
            actions, predicted = self.policy.predict_actions(batch, noise=noise, return_traces=True)
        else:
            actions = self.policy.predict_actions(batch, noise=noise)
        actions = actions.float().cpu().numpy()
        if predicted is not None:
            predicted = {cam: p.float().cpu().numpy() for cam, p in predicted.items()}
        return self.normalizer.unnormalize(self.action_key, actions).astype(np.float32), predicted


class PolicyRunner:
    """Drives a trained policy through one episode at a time (a :class:`BatchedPolicy` with one session).

    ``reset`` takes the instruction and the demonstration and derives the demo's batch entries once
    (:meth:`framework.core.method.Method.prepare_demo`: e.g. frozen-encoder features); each
    ``predict_chunk`` then normalizes the state, runs one VLM pass and ``K`` action-expert steps, and
    returns an unnormalized action chunk. Batches carry ``frame_index`` and ``episode_length`` as described
    in :class:`BatchedPolicy`.

    Args:
        policy: The trained policy (put in eval mode here).
        normalizer: The run's state/action normalizer.
        state_key: Dataset key of the state (its normalizer entry).
        action_key: Dataset key of the actions.
        embodiment_id: Action-expert projector slot.
        device: Where the policy runs.
        seed: Seed of the initial noise of the action expert (one generator per runner).
        demo_cache_dir: Demo-feature cache shared with training (None: encode every demo at reset).
    """

    def __init__(
        self,
        policy: Policy,
        normalizer: Normalizer,
        state_key: str,
        action_key: str,
        embodiment_id: int,
        device: torch.device | str = "cpu",
        seed: int = 0,
        demo_cache_dir: Path | None = None,
    ) -> None:
        self.batched = BatchedPolicy(
            policy, normalizer, state_key, action_key, embodiment_id, device, seed, demo_cache_dir
        )
        self._session: EpisodeSession | None = None

    @classmethod
    def from_run(
        cls,
        run_dir: Path,
        device: torch.device | str = "cpu",
        seed: int = 0,
        demo_cache_dir: Path | None = None,
    ) -> PolicyRunner:
        """Load the latest checkpoint of a run directory (its ``config.yaml`` and checkpoint metadata)."""
        runner = cls.__new__(cls)
        runner.batched = BatchedPolicy.from_run(run_dir, device, seed, demo_cache_dir)
        runner._session = None
        return runner

    @property
    def policy(self) -> Policy:
        """The policy."""
        return self.batched.policy

    @property
    def demo_cache_dir(self) -> Path | None:
        """The demo-feature cache read at :meth:`reset` (settable)."""
        return self.batched.demo_cache_dir

    @demo_cache_dir.setter
    def demo_cache_dir(self, value: Path | None) -> None:
        self.batched.demo_cache_dir = value

    @property
    def normalizer(self) -> Normalizer:
        """The run's state/action normalizer."""
        return self.batched.normalizer

    @property
    def step(self) -> int:
        """t, the episode step of the next observation."""
        return 0 if self._session is None else self._session.step

    @property
    def _demo(self) -> dict[str, torch.Tensor]:
        return {} if self._session is None else self._session.demo

    def reset(
        self,
        instruction: str,
        demo_frames: torch.Tensor | np.ndarray | None = None,
        demo_episode: tuple[Path, int, str] | None = None,
        episode_length: int | None = None,
    ) -> None:
        """Start an episode (see :meth:`BatchedPolicy.start`); the demo is encoded here, once."""
        self._session = self.batched.start(instruction, demo_frames, demo_episode, episode_length)

    def predict_chunk(
        self,
        images: torch.Tensor | np.ndarray,
        state: torch.Tensor | np.ndarray,
        executed: int | None = None,
    ) -> np.ndarray:
        """One action chunk for the current observation (at step :attr:`step`, then advanced).

        Args:
            images: ``(V, 3, H, W)`` uint8 camera views, in the training camera order.
            state: ``(S,)`` raw (unnormalized) state.
            executed: Actions of this chunk the caller will execute before the next call (None: all H);
                :attr:`step` advances by it.

        Returns:
            ``(H, A)`` float32 actions in the dataset's units.
        """
        if self._session is None:
            raise RuntimeError("call reset(instruction, demo_frames) before predict_chunk")
        images = torch.as_tensor(images).unsqueeze(0)
        states = np.asarray(state, dtype=np.float32)[None]
        return self.batched.predict([self._session], images, states, [executed])[0]
