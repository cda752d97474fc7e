"""Step-by-step inference for rollouts: the demo is prepared once per episode, the VLM runs once per chunk."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from framework.data.normalize import Normalizer
from framework.policy import Policy


class PolicyRunner:
    """Drives a trained policy through an episode.

    ``reset`` takes the instruction and the demonstration and derives the demo's batch entries once
    (:meth:`framework.method.Method.prepare_demo`: e.g. frozen-encoder features); each
    ``predict_chunk`` then normalizes the state, runs one VLM pass and ``K`` action-expert steps, and
    returns an unnormalized action chunk.

    The runner counts control steps: batches carry ``frame_index`` ``(1,)`` int64, the episode step ``t``
    of the observation (0 after ``reset``; each ``predict_chunk`` then advances it by the steps executed of
    its chunk, ``executed`` or the whole chunk), and, when ``reset`` was given one, ``episode_length``
    ``(1,)`` int64, the expected robot episode length (methods mapping ``t`` to demo progress read it).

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
        self.policy = policy.to(device).eval()
        self.demo_cache_dir = demo_cache_dir
        self.normalizer = normalizer
        self.state_key, self.action_key = state_key, action_key
        self.embodiment_id = embodiment_id
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self._instruction: str | None = None
        self._demo: dict[str, torch.Tensor] = {}
        self.step = 0  # t, the episode step of the next observation
        self._episode_length: int | None = None

    @classmethod
    def from_run(
        cls,
        run_dir: Path,
        device: torch.device | str = "cpu",
        seed: int = 0,
        demo_cache_dir: Path | None = None,
    ) -> PolicyRunner:
        """Load the latest checkpoint of a run directory (its ``config.yaml`` and checkpoint metadata)."""
        from framework.checkpoint import load_checkpoint
        from framework.config.loader import load_experiment
        from framework.policy import build_policy

        run_dir = Path(run_dir)
        (run,) = load_experiment(run_dir / "config.yaml")
        ckpt = load_checkpoint(run_dir, with_training_state=False)
        policy = build_policy(run.config, action_dim=int(ckpt.meta["action_dim"]))
        policy.load_state_dict(ckpt.model)
        meta = ckpt.meta
        return cls(
            policy,
            Normalizer.from_dict(meta["normalizer"]),
            meta["state_key"],
            meta["action_key"],
            int(meta["embodiment_id"]),
            device=device,
            seed=seed,
            demo_cache_dir=demo_cache_dir,
        )

    @torch.no_grad()
    def reset(
        self,
        instruction: str,
        demo_frames: torch.Tensor | np.ndarray | None = None,
        demo_episode: tuple[Path, int, str] | None = None,
        episode_length: int | None = None,
    ) -> None:
        """Start an episode; the demo is encoded here, once, and reused by every chunk.

        Args:
            instruction: The language instruction.
            demo_frames: ``(T, 3, H, W)`` uint8 demonstration (None for methods that use none).
            demo_episode: ``(dataset_root, episode, camera)`` the frames come from; with a
                ``demo_cache_dir`` and a cacheable demo encoder, the features are read from (or written
                to) the cache that training uses.
            episode_length: Expected robot episode length in steps (None: unknown), given to the method as
                ``episode_length``.
        """
        self._instruction = instruction
        self._demo = {}
        self.step = 0
        self._episode_length = None if episode_length is None else int(episode_length)
        if demo_frames is None:
            return
        frames = torch.as_tensor(demo_frames).unsqueeze(0).to(self.device)
        method = self.policy.method
        encoder = method.cacheable_demo_encoder()
        if encoder is None or demo_episode is None or self.demo_cache_dir is None:
            self._demo = method.prepare_demo(frames)
            return
        from framework.data.demo_cache import DemoFeatureCache, demo_feature_key

        root, episode, camera = demo_episode
        request = method.data_requirements().demo
        key = demo_feature_key(encoder.cache_key(), camera, request.image_size if request else None)
        features = DemoFeatureCache(self.demo_cache_dir).load_or_compute(
            Path(root), episode, key, lambda: encoder(frames)[0].cpu()
        )
        self._demo = {"demo_features": features.unsqueeze(0).to(self.device)}

    @torch.no_grad()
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
        if self._instruction is None:
            raise RuntimeError("call reset(instruction, demo_frames) before predict_chunk")
        state_n = self.normalizer.normalize(self.state_key, np.asarray(state, dtype=np.float32))
        batch: dict[str, Any] = {
            "images": torch.as_tensor(images).unsqueeze(0).to(self.device),
            "instruction": [self._instruction],
            "state": torch.as_tensor(state_n, dtype=torch.float32).unsqueeze(0).to(self.device),
            "embodiment_id": torch.tensor([self.embodiment_id], device=self.device),
            "frame_index": torch.tensor([self.step], device=self.device),
            **self._demo,
        }
        if self._episode_length is not None:
            batch["episode_length"] = torch.tensor([self._episode_length], device=self.device)
        actions = self.policy.predict_actions(batch, generator=self.generator)[0].float().cpu().numpy()
        self.step += len(actions) if executed is None else int(executed)
        return self.normalizer.unnormalize(self.action_key, actions).astype(np.float32)
