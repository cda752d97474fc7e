"""Load a run (latest checkpoint) or one of its checkpoints as a :class:`BatchedPolicy` plus its spec."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import torch

from framework.data.demos import DemoProcessor
from framework.data.meta import camera_image_size
from framework.inference import BatchedPolicy
from framework.serving.spec import ServingSpec

log = logging.getLogger(__name__)


def resolve_device(name: str | torch.device | None) -> torch.device:
    """The torch device to serve on (None: ``cuda`` when a GPU is visible, else ``cpu``).

    Raises:
        InvalidInputError: Not a device name, or a CUDA device that is not there.
    """
    from framework.core.errors import InvalidInputError

    if name is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError) as exc:
        raise InvalidInputError(f"--device: {name!r} is not a torch device ({exc})") from exc
    if device.type == "cuda" and (
        not torch.cuda.is_available() or (device.index or 0) >= torch.cuda.device_count()
    ):
        raise InvalidInputError(
            f"--device: {name!r} is not available ({torch.cuda.device_count()} CUDA device(s) visible)"
        )
    return device


def _camera_size(meta: dict[str, Any], fallback: int) -> tuple[int, int]:
    """``(H, W)`` of the training cameras: the checkpoint's ``camera_size``, else the dataset's info.json.

    Checkpoints written before ``camera_size`` was recorded name only the dataset path; on a machine without
    that dataset the backbone's input resolution (every view is resized to it inside the backbone) stands in.
    """
    if meta.get("camera_size"):
        height, width = meta["camera_size"]
        return int(height), int(width)
    info = Path(str(meta.get("dataset", ""))) / "meta" / "info.json"
    try:
        size = camera_image_size(json.loads(info.read_text())["features"][meta["cameras"][0]])
    except (OSError, KeyError, IndexError, TypeError, AttributeError, json.JSONDecodeError):
        size = None
    if size is None:
        log.warning(
            "training dataset %s not readable: expecting %dx%d camera images (the backbone's input size)",
            info,
            fallback,
            fallback,
        )
        return fallback, fallback
    return size


WEIGHT_DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}  # --weights-dtype


def load_policy(
    path: Path,
    device: torch.device | str | None = None,
    seed: int = 0,
    max_batch: int = 1,
    weights_dtype: str = "fp32",
) -> tuple[BatchedPolicy, ServingSpec]:
    """The policy of a run directory (latest checkpoint) or of one ``checkpoints/step_XXXXXXXX``.

    Args:
        path: Run directory or checkpoint directory.
        device: Where the policy runs (None: see :func:`resolve_device`).
        seed: Base seed of episodes started without their own seed.
        max_batch: Recorded in the spec (most steps per forward pass).
        weights_dtype: ``fp32`` (as trained), or ``bf16`` / ``fp16`` weights
            (:func:`framework.inference.precision.to_inference_dtype`, as GR00T N1.5 is deployed on GPUs).

    Returns:
        ``(policy, spec)``.

    Raises:
        InvalidInputError: No checkpoint or no run config there; an unavailable device.
    """
    if weights_dtype not in WEIGHT_DTYPES:
        from framework.core.errors import InvalidInputError

        choices = sorted(WEIGHT_DTYPES)
        raise InvalidInputError(f"--weights-dtype must be one of {choices}, got {weights_dtype!r}")
    policy = BatchedPolicy.from_run(Path(path), device=resolve_device(device), seed=seed)
    meta, model = policy.meta, policy.policy
    if weights_dtype != "fp32":
        from framework.inference.precision import to_inference_dtype

        to_inference_dtype(model.eval(), WEIGHT_DTYPES[weights_dtype])
    demo_cameras = dict(meta.get("demo_cameras") or {})
    demo = DemoProcessor.for_method(model.method.data_requirements(), demo_cameras)
    spec = ServingSpec(
        run=str(meta.get("run", meta["run_name"])),
        method=model.method.config.type,
        checkpoint=meta["checkpoint"],
        step=int(meta["step"]),
        action_horizon=policy.action_horizon,
        action_dim=int(meta["action_dim"]),
        state_dim=int(meta["state_dim"]),
        cameras=tuple(meta["cameras"]),
        image_size=_camera_size(meta, int(model.backbone.image_size)),
        demo_mode=demo.mode,
        demo_num_frames=demo.num_frames,
        demo_image_size=demo.image_size,
        max_batch=max_batch,
        demo_camera=(demo.camera or meta.get("demo_dataset_camera")) if demo.needs_demo else None,
        demo_cameras=demo.demo_cameras,
    )
    return policy, spec
