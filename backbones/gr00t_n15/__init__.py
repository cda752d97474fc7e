"""GR00T N1.5 backbone: Eagle VLM (SigLIP + truncated Qwen3) and the flow-matching action expert.

Importing this package registers the ``gr00t_n15`` backbone config; the network classes are imported
lazily (``Gr00tN15Config.build()`` or ``backbones.gr00t_n15.model``) so that reading experiment files
does not import transformers.
"""

from backbones.gr00t_n15.config import Gr00tN15Config

__all__ = ["Gr00tN15Config"]
