"""The 24 atomic RoboCasa v0.2 tasks of RoboCasa-DC: category, rollout horizon, TIR, instruction source.

Names are RoboCasa **v0.2** class names (``robocasa/environments/kitchen/single_stage/*.py`` at tag
``v0.2``; RoboCasa365 on ``main`` renamed them). Horizons are v0.2's ``SINGLE_STAGE_TASK_DATASETS``
``horizon`` values; TIR (target interaction ratio, percent of a static view) is the paper's Table 3.
"""

from __future__ import annotations

from dataclasses import dataclass

# Where an episode's instruction comes from: RoboCasa generates one per episode (object and fixture names
# of that scene), so neither the training data nor the client uses a fixed string per task.
INSTRUCTION_SOURCE = "ep_meta.lang"  # evaluation: env.get_ep_meta()["lang"] after reset (v0.2)
TRAINING_INSTRUCTION_KEY = "annotation.human.action.task_description"  # GR00T data: index into tasks.jsonl


@dataclass(frozen=True)
class RoboCasaTask:
    """One atomic task."""

    name: str  # RoboCasa v0.2 env name (robosuite.make(env_name=...))
    category: str  # action category (v0.2 class file: pnp, doors, drawer, sink, stove, coffee, microwave)
    horizon: int  # evaluation step limit (v0.2 dataset registry `horizon`, 20 Hz control)
    tir: float  # target interaction ratio, percent (paper Table 3; lower = more precision-sensitive)
    instruction_source: str = INSTRUCTION_SOURCE  # where the episode's instruction comes from


def _task(name: str, category: str, horizon: int, tir: float) -> tuple[str, RoboCasaTask]:
    return name, RoboCasaTask(name, category, horizon, tir)


TASKS: dict[str, RoboCasaTask] = dict(
    [
        _task("CloseDoubleDoor", "doors", 700, 6.403),
        _task("CloseDrawer", "drawer", 500, 4.736),
        _task("CloseSingleDoor", "doors", 500, 8.801),
        _task("CoffeePressButton", "coffee", 300, 0.092),
        _task("CoffeeServeMug", "coffee", 600, 0.507),
        _task("CoffeeSetupMug", "coffee", 600, 0.708),
        _task("OpenDoubleDoor", "doors", 1000, 1.349),
        _task("OpenDrawer", "drawer", 500, 0.281),
        _task("OpenSingleDoor", "doors", 500, 0.439),
        _task("PnPCabToCounter", "pnp", 500, 0.427),
        _task("PnPCounterToCab", "pnp", 500, 0.671),
        _task("PnPCounterToMicrowave", "pnp", 600, 0.452),
        _task("PnPCounterToSink", "pnp", 700, 0.153),
        _task("PnPCounterToStove", "pnp", 500, 0.366),
        _task("PnPMicrowaveToCounter", "pnp", 500, 0.275),
        _task("PnPSinkToCounter", "pnp", 500, 0.165),
        _task("PnPStoveToCounter", "pnp", 500, 0.165),
        _task("TurnOffMicrowave", "microwave", 500, 0.262),
        _task("TurnOffSinkFaucet", "sink", 500, 0.116),
        _task("TurnOffStove", "stove", 500, 0.049),
        _task("TurnOnMicrowave", "microwave", 500, 0.470),
        _task("TurnOnSinkFaucet", "sink", 500, 0.189),
        _task("TurnOnStove", "stove", 500, 0.067),
        _task("TurnSinkSpout", "sink", 500, 0.336),
    ]
)
