"""The floor of dcvla: what every other package may import, and the one import surface of plugin authors.

``framework.core`` imports nothing else of dcvla (the import contract in ``pyproject.toml``, checked by
``lint-imports`` in CI, keeps it so). It holds

* the errors (:mod:`framework.core.errors`),
* the registries of methods, backbones and benchmarks (:mod:`framework.core.registry`),
* the strict config base classes (:mod:`framework.core.config`),
* the backbone hooks (:mod:`framework.core.hooks`),
* the method plugin API and its data requests (:mod:`framework.core.method`),
* the benchmark plugin API and its evaluation episodes (:mod:`framework.core.benchmark`),
* a process's share of the global training batch (:mod:`framework.core.shard`).

A method plugin needs only this package (and ``backbones`` for the backbone it builds on)::

    from framework.core import METHODS, Method, MethodConfig, HookInputs, DataRequirements, DemoVideo

Names are resolved on first use (PEP 562), so that ``import framework.core`` stays light: validating an
experiment file imports no torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "errors": (
        "DcvlaError",
        "InvalidInputError",
        "ConfigError",
        "DatasetError",
        "EvaluationInterrupted",
        "NonFiniteLossError",
        "TrainingInterrupted",
        "did_you_mean",
    ),
    "registry": ("Registry", "RegistryError", "PluginLoadError", "METHODS", "BACKBONES", "BENCHMARKS"),
    "config": ("StrictModel", "RegisteredConfig"),
    "hooks": ("HookInputs", "BackboneOutput"),
    "backbone": ("Backbone",),
    "method": (
        "Method",
        "MethodConfig",
        "DataRequirements",
        "DemoVideo",
        "DemoFramePair",
        "ExtraFeature",
        "FramePairLabels",
    ),
    "keys": (
        "IMAGES",
        "IMAGE_MASK",
        "STATE",
        "ACTIONS",
        "ACTION_IS_PAD",
        "INSTRUCTION",
        "EMBODIMENT_ID",
        "EPISODE_INDEX",
        "FRAME_INDEX",
        "DEMO_FRAMES",
        "DEMO_FEATURES",
        "ROBOT_FRAMES",
        "ROBOT_FEATURES",
        "DEMO_PAIR",
        "DEMO_VIDEO_TOKENS",
    ),
    "benchmark": ("Benchmark", "BenchmarkConfig", "EvalEpisode", "EnvFactory", "noise_seed", "benchmark_for"),
    "shard": ("BatchShard", "WHOLE_BATCH"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = [  # = the names of _EXPORTS (tests/framework/test_core.py checks)
    "ACTIONS",
    "ACTION_IS_PAD",
    "BACKBONES",
    "BENCHMARKS",
    "DEMO_FEATURES",
    "DEMO_FRAMES",
    "DEMO_PAIR",
    "DEMO_VIDEO_TOKENS",
    "EMBODIMENT_ID",
    "EPISODE_INDEX",
    "FRAME_INDEX",
    "IMAGES",
    "IMAGE_MASK",
    "INSTRUCTION",
    "METHODS",
    "ROBOT_FEATURES",
    "ROBOT_FRAMES",
    "STATE",
    "WHOLE_BATCH",
    "Backbone",
    "BackboneOutput",
    "BatchShard",
    "Benchmark",
    "BenchmarkConfig",
    "ConfigError",
    "DataRequirements",
    "DatasetError",
    "DcvlaError",
    "DemoFramePair",
    "DemoVideo",
    "EnvFactory",
    "EvalEpisode",
    "EvaluationInterrupted",
    "ExtraFeature",
    "FramePairLabels",
    "HookInputs",
    "InvalidInputError",
    "Method",
    "MethodConfig",
    "NonFiniteLossError",
    "PluginLoadError",
    "RegisteredConfig",
    "Registry",
    "RegistryError",
    "StrictModel",
    "TrainingInterrupted",
    "benchmark_for",
    "did_you_mean",
    "noise_seed",
]

if TYPE_CHECKING:
    from framework.core.backbone import Backbone
    from framework.core.benchmark import (
        Benchmark,
        BenchmarkConfig,
        EnvFactory,
        EvalEpisode,
        benchmark_for,
        noise_seed,
    )
    from framework.core.config import RegisteredConfig, StrictModel
    from framework.core.errors import (
        ConfigError,
        DatasetError,
        DcvlaError,
        EvaluationInterrupted,
        InvalidInputError,
        NonFiniteLossError,
        TrainingInterrupted,
        did_you_mean,
    )
    from framework.core.hooks import BackboneOutput, HookInputs
    from framework.core.keys import (
        ACTION_IS_PAD,
        ACTIONS,
        DEMO_FEATURES,
        DEMO_FRAMES,
        DEMO_PAIR,
        DEMO_VIDEO_TOKENS,
        EMBODIMENT_ID,
        EPISODE_INDEX,
        FRAME_INDEX,
        IMAGE_MASK,
        IMAGES,
        INSTRUCTION,
        ROBOT_FEATURES,
        ROBOT_FRAMES,
        STATE,
    )
    from framework.core.method import (
        DataRequirements,
        DemoFramePair,
        DemoVideo,
        ExtraFeature,
        FramePairLabels,
        Method,
        MethodConfig,
    )
    from framework.core.registry import (
        BACKBONES,
        BENCHMARKS,
        METHODS,
        PluginLoadError,
        Registry,
        RegistryError,
    )
    from framework.core.shard import WHOLE_BATCH, BatchShard


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        exports = ", ".join(__all__)
        raise AttributeError(f"module 'framework.core' has no attribute {name!r}; it exports {exports}")
    value = getattr(importlib.import_module(f"framework.core.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
