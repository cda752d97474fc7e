"""Choose MuJoCo's offscreen OpenGL backend before MuJoCo is imported.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported. On a machine without a display the
choices are ``egl`` (Mesa's llvmpipe on a CPU; measured slightly faster) and ``osmesa``. A value the user
set is always kept.
"""

from __future__ import annotations

import ctypes.util
import os

GL_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}  # MUJOCO_GL value -> shared library that backend loads
INSTALL_HINT = (
    "Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6 "
    "(scripts/setup.sh does this when run as root)"
)


def select_gl_backend() -> str | None:
    """Set ``MUJOCO_GL`` to the first available headless backend unless it is already set.

    Returns:
        The backend in effect (``"egl"``, ``"osmesa"``, a user's value), or None when no GL library was
        found (rendering will then fail; :func:`require_gl` explains how to fix it).
    """
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for backend, library in GL_LIBRARIES.items():
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
    return None


def require_gl() -> str:
    """The backend in effect, or a RuntimeError naming the libraries to install.

    Raises:
        RuntimeError: Neither libEGL nor libOSMesa is installed and ``MUJOCO_GL`` is unset.
    """
    backend = select_gl_backend()
    if backend is None:
        raise RuntimeError(
            f"offscreen rendering needs libEGL or libOSMesa, neither was found; {INSTALL_HINT}"
        )
    return backend
