"""Config of the UniSkill baseline (paper App. B): a frozen ISD skill of demo frames (j, j+k) as one token."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Literal

from pydantic import Field

from framework.core import METHODS, MethodConfig

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15
    from methods.uniskill.method import UniSkillMethod


@METHODS.register("uniskill")
class UniSkillConfig(MethodConfig):
    """UniSkill: frozen-ISD skill of demo frames (j, j + k), projected to one video token; no auxiliary loss.

    Defaults follow the paper (App. B: k = 20, one token after the image/language tokens) and
    ``shared/reference/methods.md`` §2 ("Choices", [G]): frozen ISD, trainable Linear(64 -> D) + LayerNorm,
    skills from the paired demo (UniSkill's hindsight skills from the robot's own video are
    ``skill_source: robot``). The demo index is the paper's raw ``j = t`` (App. B: "the demonstration
    frames at t and t+k"), the same rule in training and at test; ``index_mapping: progress``
    (``j = round(t / (L_robot - 1) * (L_demo - 1))``) is the option.
    """

    tiny_overrides: ClassVar[dict[str, Any]] = {"isd_size": "tiny"}

    isd_size: Literal["tiny", "full"] = "full"  # ISD preset (full = the official IDM dims)
    isd_pretrained: str | None = None  # ISD weights (official idm.pth or `dcvla pretrain uniskill-isd`)
    depth_pretrained: str | None = None  # local HF dir of Depth-Anything-V2-Small-hf (None: random init)
    rgb_pretrained: str | None = None  # local HF dir of an ImageNet ResNet-18 (None: random init)
    skill_interval: int = Field(20, ge=0)  # k, demo frames between the two frames of a skill (paper: 20)
    # robot step t -> demo index j: raw j = t (the paper's "frames at t and t+k"), or progress (see README)
    index_mapping: Literal["progress", "raw"] = "raw"
    skill_source: Literal["demo", "robot"] = "demo"  # training skills: paired demo or own video (hindsight)
    demo_camera: str | None = None  # demo camera of the skill frames (None: the demo dataset's first)
    robot_camera: str = "observation.images.front"  # robot camera of hindsight skills (skill_source robot)
    pair_image_size: int | None = Field(None, ge=16)  # loader resize of the pair (None: native; ISD resizes)
    table_batch: int = Field(64, ge=1)  # frame pairs per ISD call when prepare_demo builds the skill table

    def random_frozen_encoders(self) -> list[str]:
        """``isd_pretrained`` when the full ISD is built without weights.

        A weights file without depth weights and no ``depth_pretrained`` is refused when the ISD is built
        (``backbones.uniskill.isd.build_isd``).
        """
        return (
            ["isd_pretrained (UniSkill ISD, full)"]
            if self.isd_size == "full" and not self.isd_pretrained
            else []
        )

    def build(self, backbone: Gr00tN15) -> UniSkillMethod:
        """Create the method (frozen ISD and the trainable skill projection)."""
        from methods.uniskill.method import UniSkillMethod

        return UniSkillMethod(self, backbone)
