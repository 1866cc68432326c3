"""render stage: offscreen review of motions and libraries, with no display and no GPU required.

The functions other stages call (imported lazily: `import impress.render` loads no GL):

    render_turntable(motion, out_dir, *, steps=24, size=512, frame=None, play=True, exr=False,
                     meta=None, gif=None) -> list[Path]          # frame_NNNN.png (+ .exr), optional GIF
    contact_sheet(cells, out_path, *, row_labels=None, col_labels=None, title=None,
                  cell_size=(256, 256)) -> Path                  # cells: rows x cols of (image, label)|None
    plot_joint_angles(series, joints, out_path, *, cycles=None, title=None, roles=None) -> Path
    key_pose_strip(motion, out_path, *, poses=4, size=(128, 160), cycle_s=None) -> Path  # a sheet cell
    write_review(library_dir, out_dir=None, *, size=256, steps=24, joints=None, strips=False) -> Path
    load_render_input(path, variant="impression=sad_p050") -> (Motion, meta)

Modules: gl (EGL context, GLContextError), scene (instanced capsule skeleton, ground, lights, camera),
turntable (Turntable, render_turntable, key_pose_strip), skin (skinned meshes), images (OpenImageIO
PNG/EXR/GIF with metadata), sheet, plots, review, source (layers, BVH, asset roots with a variant selected).
"""

from __future__ import annotations

from typing import Any

_EXPORTS = {
    "render_turntable": "impress.render.turntable",
    "Turntable": "impress.render.turntable",
    "key_pose_strip": "impress.render.turntable",
    "contact_sheet": "impress.render.sheet",
    "plot_joint_angles": "impress.render.plots",
    "write_review": "impress.render.review",
    "load_render_input": "impress.render.source",
    "GLContextError": "impress.render.gl",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'impress.render' has no attribute {name!r}")
