"""UniSkill baseline (paper App. B): one frozen-ISD skill token of the demo frames (j, j + k)."""

from methods.uniskill.config import UniSkillConfig

__all__ = ["UniSkillConfig"]
