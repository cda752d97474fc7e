"""The registered benchmarks: simulated ones the framework generates data on and evaluates policies in.

Importing this package registers the built-in benchmarks (``tabletop``, ``robocasa_dc``) in
:data:`framework.core.registry.BENCHMARKS`; it starts no simulator and sets no environment variable.
"""

from framework.benchmarks.robocasa_dc import benchmark as _robocasa_dc  # noqa: F401  (registers "robocasa_dc")
from framework.benchmarks.tabletop import benchmark as _tabletop  # noqa: F401  (registers "tabletop")
