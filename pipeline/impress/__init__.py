"""impress: a USD production pipeline for motion capture and frequency-domain impression synthesis.

The public API (each name imported on first use, so `import impress` stays cheap):

    import impress
    motion = impress.load_motion("walk.bvh", units="cm")             # BVH or USD capture layer -> Motion
    impress.write_capture_layer(motion, "walk.usdc")                  # Motion -> UsdSkel capture layer
    std, sad = impress.analyze(motion), impress.analyze(impress.load_motion("sad.bvh"))
    result = impress.synthesize(std, [(sad, 0.5)])                    # -> BlendResult(motion, info)
    impress.blend(motion, [(sad_motion, 0.5)])                        # analyze + synthesize
    impress.blend_files("walk.bvh", [("sad.bvh", 0.5, None)], "half_sad.usdc")
    impress.build_library("walker.toml", "lib/")                      # the Dask-built variant library
    impress.render_turntable(motion, "renders/walk", steps=24)        # offscreen PNG frames (+ GIF)

Importing the package registers the project's codeless USD schemas (ImpressionAPI, CaptureAPI) before
any stage is opened (impress._schemas).
"""

from __future__ import annotations

from typing import Any

from impress._schemas import register_schemas

__version__ = "0.1.0"

register_schemas()

_EXPORTS = {
    "Motion": "impress.motion",
    "Skeleton": "impress.motion",
    "load_motion": "impress.usd.load",
    "ingest": "impress.ingest",
    "write_capture_layer": "impress.usd.skel",
    "analyze": "impress.spectral",
    "synthesize": "impress.spectral",
    "blend": "impress.spectral",
    "blend_files": "impress.usd.blends",
    "build_library": "impress.batch",
    "load_spec": "impress.batch.spec",
    "render_turntable": "impress.render",
    "write_review": "impress.render",
    "features_of": "impress.analysis",
    "InputError": "impress.errors",
}

__all__ = sorted([*_EXPORTS, "register_schemas", "__version__"])


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'impress' has no attribute {name!r}")
