"""RoboCasa-DC (paper §4, App. A): the 24 RoboCasa v0.2 atomic tasks, the two splits, the evaluation seeds.

Metadata only: nothing here imports robocasa (which lives in its own Python environment, see
``docs/robocasa.md``); the simulator side is ``scripts/robocasa_client.py``.
"""

from framework.benchmarks.robocasa_dc.splits import EVAL_SEEDS, SPLITS, RoboCasaSplit
from framework.benchmarks.robocasa_dc.tasks import TASKS, RoboCasaTask

__all__ = ["EVAL_SEEDS", "SPLITS", "TASKS", "RoboCasaSplit", "RoboCasaTask"]
