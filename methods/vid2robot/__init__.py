"""``vid2robot``: the Vid2Robot baseline (SigLIP video tokens; video-video, video-text contrastive losses)."""

from methods.vid2robot.config import Vid2RobotConfig

__all__ = ["Vid2RobotConfig"]
