"""A robosuite tabletop benchmark: 12 demo-conditioned tasks for the Panda and the GR1 humanoid.

Importing this package filters robosuite's INFO/WARNING chatter (its import-time warnings included) out of
its logger, and nothing else: the modules that import robosuite (``scene``, ``env``, ``experts``, and
``objects`` inside its functions) first pick MuJoCo's offscreen GL backend (``MUJOCO_GL``: egl, else
osmesa, unless already set; :mod:`framework.benchmarks.gl`), so validating an experiment file or listing
the tasks leaves the environment alone. ``tasks``, ``splits``, ``plans`` and ``benchmark`` import nothing
heavy.
"""

from __future__ import annotations

import logging
from types import ModuleType

from framework.benchmarks.gl import select_gl_backend

ROBOSUITE_LOGGER = "robosuite_logs"  # robosuite's logger name (robosuite.utils.log_utils)


class _OnlyErrors(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


def quiet_robosuite_log() -> None:
    """Drop robosuite's log records below ERROR (works before and after robosuite is imported)."""
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # PyOpenGL's "No OpenGL_accelerate" INFO line
    logger = logging.getLogger(ROBOSUITE_LOGGER)
    if not any(isinstance(f, _OnlyErrors) for f in logger.filters):
        logger.addFilter(_OnlyErrors())


quiet_robosuite_log()


def import_robosuite() -> ModuleType:
    """Pick the GL backend, then import robosuite with its log quieted to errors.

    Raises:
        ImportError: robosuite is not installed.
    """
    select_gl_backend()
    quiet_robosuite_log()
    import robosuite

    logging.getLogger(ROBOSUITE_LOGGER).setLevel(logging.ERROR)
    return robosuite
