"""The map file of ``dcvla data import-mcap``: which MCAP topics become which dataset features.

Example (a Panda recorded with ROS 2; see docs/real_robot.md for every field)::

    fps: 20
    robot_type: panda
    instruction: pick up the red block           # default instruction of every file
    instructions: {episode_003.mcap: push the cup}
    cameras:
      front:
        topic: /camera/front/image_raw/compressed
        calibration:                              # meta/cameras.json entry (OpenCV convention)
          intrinsics: [[600, 0, 319.5], [0, 600, 239.5], [0, 0, 1]]
          extrinsics_world_to_camera: [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1.5], [0, 0, 0, 1]]
    state:
      - {topic: /joint_states, joints: [panda_joint1, panda_joint2, panda_joint3]}
    gripper: {topic: /joint_states, joints: [panda_finger_joint1]}
    eef_pos: {topic: /eef_pose, field: pose.position}
    action: {kind: next_state}
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import Field, ValidationError, model_validator

from framework.core.config import StrictModel
from framework.core.errors import DatasetError


class SignalMap(StrictModel):
    """Numbers read from the messages of one topic.

    Exactly one way of reading applies: ``joints`` (``sensor_msgs/msg/JointState`` or
    ``foxglove.JointStates``: one value per named joint, each its own stream, so joints split over several
    messages of a topic are fine), ``child_frame`` (``tf2_msgs/msg/TFMessage`` / ``foxglove.FrameTransform``
    / ``FrameTransforms``: the transform whose ``child_frame_id`` matches, other messages are skipped) or a
    plain ``field`` path (e.g. ``pose.position`` of a ``geometry_msgs/msg/PoseStamped``, ``data`` of a
    ``std_msgs/msg/Float64``). A field value may be a number, a list of numbers or an ``{x, y, z[, w]}``
    mapping (flattened in that order).
    """

    topic: str  # MCAP topic, e.g. "/joint_states"
    joints: list[str] | None = Field(None, min_length=1)  # JointState: these joints, in this order
    child_frame: str | None = None  # TF: the transform with this child_frame_id
    field: str | None = None  # dotted path (list indices allowed: "position.0"); defaults below
    names: list[str] | None = None  # feature names of the values (default: joints, or field.x/y/z)

    def resolved_field(self) -> str:
        """The field path read: ``field``, else ``position`` (joints) or ``translation`` (TF)."""
        if self.field is not None:
            return self.field
        return "position" if self.joints is not None else "translation"

    @model_validator(mode="after")
    def _one_way(self) -> SignalMap:
        if self.joints is not None and self.child_frame is not None:
            raise ValueError("give at most one of joints and child_frame")
        if self.joints is None and self.child_frame is None and self.field is None:
            raise ValueError("give joints (JointState), child_frame (TF) or a field path")
        return self


class CameraMap(StrictModel):
    """One camera: an image topic and, optionally, its calibration."""

    topic: str  # foxglove.CompressedImage / RawImage, sensor_msgs/msg/CompressedImage or Image
    resize: list[int] | None = Field(None, min_length=2, max_length=2)  # [height, width] stored (None: as is)
    # meta/cameras.json entry (intrinsics, extrinsics_world_to_camera or extrinsics_eef_to_camera, static,
    # flip_vertical); width/height default to the recorded image size (the image K refers to)
    calibration: dict[str, Any] | None = None


class ActionMap(StrictModel):
    """How the action column is made."""

    kind: Literal["next_state", "command"] = "next_state"  # next_state: a_t = s_{t+1} (last: s_T)
    command: list[SignalMap] = Field(default_factory=list)  # kind "command": concatenated, like state


class PairingMap(StrictModel):
    """``meta/pairing.json`` of a demo-only import: demo episode i pairs with robot episode i (file order)."""

    paired_with: str  # the robot dataset's directory name (as meta/pairing.json stores it)
    pairs: list[list[int]] | None = None  # [[demo_episode, robot_episode], ...] (None: [[i, i], ...])


class McapMap(StrictModel):
    """The whole map file (validated strictly: unknown keys and wrong types are errors)."""

    fps: int = Field(ge=1, le=1000)  # dataset frame rate; every stream is resampled to it
    robot_type: str | None = None  # info.json robot_type ("human" for human demonstrations)
    demo_only: bool = False  # video only (human demos): no state, action or eef_pos
    instruction: str | None = None  # default instruction of every file
    instructions: dict[str, str] = Field(default_factory=dict)  # per file name (or stem): instruction
    cameras: dict[str, CameraMap] = Field(min_length=1)  # camera name -> observation.images.<name>
    state: list[SignalMap] = Field(default_factory=list)  # observation.state = these values, in order
    gripper: SignalMap | None = None  # appended to the state (and so to next_state actions)
    eef_pos: SignalMap | None = None  # observation.eef_pos (3 values, world = calibration frame)
    action: ActionMap = Field(default_factory=ActionMap)  # the action column (not for demo_only)
    use_videos: bool = True  # mp4 cameras (False: PNG images inside the parquet)
    vcodec: Literal["libsvtav1", "h264"] = "libsvtav1"  # video codec (h264: faster to encode)
    pairing: PairingMap | None = None  # demo_only: meta/pairing.json with a robot dataset

    @model_validator(mode="after")
    def _consistent(self) -> McapMap:
        if self.demo_only:
            given = [k for k in ("gripper", "eef_pos") if getattr(self, k) is not None]
            given += ["state"] if self.state else []
            given += ["action"] if "action" in self.model_fields_set else []
            if given:
                raise ValueError(f"demo_only: true takes cameras only; remove {', '.join(given)}")
        else:
            if not self.state:
                raise ValueError("state: required (a list of signals) unless demo_only is true")
            if self.pairing is not None:
                raise ValueError(
                    "pairing: only for demo_only imports (a demo dataset pairs with a robot one)"
                )
        if self.action.kind == "command" and not self.action.command:
            raise ValueError("action.command: required (signals) for action kind 'command'")
        for name, cam in self.cameras.items():
            if not name or "." in name or "/" in name:
                raise ValueError(f"cameras: {name!r} is not a plain camera name (no dots or slashes)")
            if cam.resize is not None and min(cam.resize) < 1:
                raise ValueError(f"cameras.{name}.resize: expected [height, width] > 0, got {cam.resize}")
        return self

    def signals(self) -> dict[str, list[SignalMap]]:
        """The numeric features and their signals: ``observation.state``, ``action`` (command), eef."""
        out: dict[str, list[SignalMap]] = {}
        if self.state:
            out["observation.state"] = [*self.state, *([self.gripper] if self.gripper else [])]
        if self.eef_pos is not None:
            out["observation.eef_pos"] = [self.eef_pos]
        if not self.demo_only and self.action.kind == "command":
            out["action"] = list(self.action.command)
        return out

    def instruction_for(self, path: Path) -> str:
        """The instruction of one recording: ``instructions[name]``, ``instructions[stem]``, else the default.

        Raises:
            DatasetError: Neither is given (names the file).
        """
        for key in (path.name, path.stem):
            if key in self.instructions:
                return self.instructions[key]
        if self.instruction is None:
            raise DatasetError(
                path, "no instruction: set `instruction:` or `instructions: {file name: text}`"
            )
        return self.instruction


def load_map(path: str | Path) -> McapMap:
    """Read and validate a map file (YAML).

    Raises:
        ConfigValidationError: Every problem of the file, each as ``file: key.path: message``.
        DatasetError: The file is missing or not YAML.
    """
    from framework.core.validation import ConfigValidationError, translate_validation_error

    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError as exc:
        raise DatasetError(path, "map file is missing") from exc
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise DatasetError(path, f"cannot read the map file as YAML: {exc}") from exc
    if not isinstance(raw, dict):
        raise DatasetError(path, "expected a mapping (fps, cameras, state, ...)")
    try:
        return McapMap.model_validate(raw)
    except ValidationError as exc:
        raise ConfigValidationError(str(path), translate_validation_error(exc, McapMap)) from None
