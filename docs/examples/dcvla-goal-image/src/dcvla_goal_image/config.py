"""Config of ``goal_image``; importing this module registers it (the entry point names this module)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pydantic import Field, model_validator

from framework.core import METHODS, MethodConfig

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15
    from dcvla_goal_image.method import GoalImageMethod


@METHODS.register("goal_image")
class GoalImageConfig(MethodConfig):
    """Condition on the demo's last frame as patch tokens, plus learnable query tokens."""

    image_size: int = Field(32, ge=8)  # goal frame resized to this square size, pixels
    patch_size: int = Field(8, ge=2)  # square patch size; image_size must be a multiple
    num_query_tokens: int = Field(2, ge=0)  # learnable query tokens (hook 2)
    chunk_mean_weight: float = Field(0.1, ge=0)  # weight of the auxiliary `chunk_mean` loss (0: off)

    @model_validator(mode="after")
    def _whole_patches(self) -> GoalImageConfig:
        # a validator, not a check in build(): `dcvla validate` reports it before anything is built
        if self.image_size % self.patch_size:
            raise ValueError(
                f"image_size ({self.image_size}) must be a multiple of patch_size ({self.patch_size})"
            )
        return self

    def build(self, backbone: Gr00tN15) -> GoalImageMethod:
        """Create the method (the heavy import stays here)."""
        from dcvla_goal_image.method import GoalImageMethod

        return GoalImageMethod(self, backbone)
