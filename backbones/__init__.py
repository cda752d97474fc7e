"""Networks: the GR00T N1.5 backbone and shared encoders."""

import backbones.gr00t_n15  # noqa: F401  (registers the "gr00t_n15" backbone config)
