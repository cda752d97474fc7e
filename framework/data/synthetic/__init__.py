"""The procedural synthetic world: a scripted tabletop rendered by a numpy rasterizer, as LeRobot datasets.

One world, three modules: ``world`` (cameras with real calibration, scene objects, embodiments, the
rasterizer), ``dataset`` (:func:`write_synthetic_dataset`: robot episodes and paired cross-embodiment
demos) and ``config`` (:class:`SyntheticDataConfig`, the ``data.synthetic`` section). It is not the
MuJoCo tabletop benchmark (:mod:`framework.benchmarks.tabletop`), which simulates physics.

``from framework.data.synthetic import write_synthetic_dataset, SyntheticDataConfig`` loads the module
it needs on first use, so validating an experiment file does not load the renderer.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_MODULE_OF = {"write_synthetic_dataset": "dataset", "SyntheticDataConfig": "config"}
__all__ = ["SyntheticDataConfig", "write_synthetic_dataset"]

if TYPE_CHECKING:
    from framework.data.synthetic.config import SyntheticDataConfig
    from framework.data.synthetic.dataset import write_synthetic_dataset


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'framework.data.synthetic' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"framework.data.synthetic.{module}"), name)
    globals()[name] = value
    return value
