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
import threading

import numpy as np

from impress.errors import InputError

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

        renderer = pyrender.OffscreenRenderer(int(width), int(height))
    except Exception as exc:  # EGL/Mesa missing or broken: ImportError, ValueError, RuntimeError, GLError
        detail = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise GLContextError(f"no GL context could be made on EGL ({detail}); {SETUP_HINT}") from None
    _keep_display_alive(renderer._platform)
    return renderer


_shared = threading.local()


def shared_renderer(width: int, height: int):
    """This thread's renderer of width x height, made once and kept: a turntable after the first pays
    no context creation and no shader compilation (pyrender caches its programs per renderer). An EGL
    context is current in one thread at a time, hence one per thread. Free them with release_shared()."""
    pool = getattr(_shared, "pool", None)
    if pool is None:
        pool = _shared.pool = {}
    key = (int(width), int(height))
    if key not in pool:
        pool[key] = offscreen_renderer(*key)
    return pool[key]


def release_shared() -> None:
    """Delete this thread's shared renderers (their GL contexts)."""
    pool = getattr(_shared, "pool", None) or {}
    while pool:
        _, r = pool.popitem()
        r.delete()


def _keep_display_alive(platform) -> None:
    """pyrender's EGLPlatform.delete_context calls eglTerminate on the EGL display, which every
    context of the process shares: deleting one renderer would kill all the others (EGL_BAD_DISPLAY
    on their next render). Make delete destroy only this renderer's own context."""

    def delete_context() -> None:
        from OpenGL.EGL import EGL_NO_CONTEXT, EGL_NO_SURFACE, eglDestroyContext, eglMakeCurrent

        if platform._egl_display is not None and platform._egl_context is not None:
            eglMakeCurrent(platform._egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)
            eglDestroyContext(platform._egl_display, platform._egl_context)
        platform._egl_context = None
        platform._egl_display = None

    if hasattr(platform, "_egl_display"):
        platform.delete_context = delete_context


def renderer_info(renderer) -> dict[str, str]:
    """GL vendor/renderer/version strings of a live renderer's context (e.g. 'llvmpipe (LLVM 15...)')."""
    from OpenGL import GL

    renderer._platform.make_current()
    return {
        k: GL.glGetString(v).decode("ascii", "replace")
        for k, v in (("vendor", GL.GL_VENDOR), ("renderer", GL.GL_RENDERER), ("version", GL.GL_VERSION))
    }
