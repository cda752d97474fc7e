"""A robosuite tabletop benchmark: 12 demo-conditioned tasks for the Panda and the GR1 humanoid.

Importing this package picks MuJoCo's offscreen GL backend (``MUJOCO_GL``: egl, else osmesa, unless already
set; :mod:`framework.benchmarks.gl`), and
filters robosuite's INFO/WARNING chatter (its import-time warnings included) out of its logger. The
robosuite-dependent modules (``objects``, ``scene``, ``env``, ``experts``) import it through that function;
``tasks`` and ``plans`` import nothing heavy.
"""

from __future__ import annotations

import logging
from types import ModuleType

from framework.benchmarks.gl import select_gl_backend

select_gl_backend()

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
    """Import robosuite with its log quieted to errors; raises ImportError when it is not installed."""
    quiet_robosuite_log()
    import robosuite

    logging.getLogger(ROBOSUITE_LOGGER).setLevel(logging.ERROR)
    return robosuite
