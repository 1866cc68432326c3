"""The offscreen GL context: pyrender on EGL (Mesa llvmpipe on a CPU, NVIDIA EGL on a GPU), no display.

Import this module before anything that imports PyOpenGL: PyOpenGL picks its platform once, at its
first import, from PYOPENGL_PLATFORM, and pyrender 0.1.45 (which pins PyOpenGL 3.1.0) only works
headless through EGL here (its OSMesa path needs a newer PyOpenGL). It also restores `np.infty`,
which pyrender's `Scene.bounds` still uses and numpy 2 removed.

When no context can be made (EGL or Mesa libraries missing, no EGL device), `offscreen_renderer`
raises GLContextError, one line saying what to install; the CLI prints it and exits with status 2.
"""

from __future__ import annotations

import os

import numpy as np

from pipeline.errors import InputError

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
if not hasattr(np, "infty"):  # numpy 2 removed the alias; pyrender 0.1.45 still uses it
    np.infty = np.inf

SETUP_HINT = (
    "install Debian's libegl1 libegl-mesa0 libgl1-mesa-dri (tools/system_deps.sh does) and run with "
    "PYOPENGL_PLATFORM=egl"
)


class GLContextError(InputError):
    """No offscreen OpenGL context could be made on this machine (a setup problem, not a crash)."""


def offscreen_renderer(width: int, height: int):
    """A pyrender OffscreenRenderer of width x height on EGL; GLContextError when none can be made."""
    platform = os.environ.get("PYOPENGL_PLATFORM", "")
    if platform != "egl":
        raise GLContextError(
            f"no GL context: PYOPENGL_PLATFORM is {platform!r}; offscreen rendering needs 'egl' ({SETUP_HINT})"
        )
    try:
        import pyrender

        return pyrender.OffscreenRenderer(int(width), int(height))
    except Exception as exc:  # EGL/Mesa missing or broken: ImportError, ValueError, RuntimeError, GLError
        detail = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise GLContextError(f"no GL context could be made on EGL ({detail}); {SETUP_HINT}") from None


def renderer_info(renderer) -> dict[str, str]:
    """GL vendor/renderer/version strings of a live renderer's context (e.g. 'llvmpipe (LLVM 15...)')."""
    from OpenGL import GL

    renderer._platform.make_current()
    return {
        k: GL.glGetString(v).decode("ascii", "replace")
        for k, v in (("vendor", GL.GL_VENDOR), ("renderer", GL.GL_RENDERER), ("version", GL.GL_VERSION))
    }
