"""UniSkill's Inverse Skill Dynamics (ISD) network: two frames -> one 64-d skill.

Import-light: importing the package loads only the config; ``backbones.uniskill.isd`` imports torch and
transformers.
"""

from backbones.uniskill.config import ISDConfig

__all__ = ["ISDConfig"]
