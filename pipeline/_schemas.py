"""Registration of the project's codeless USD schemas (schemas/plugInfo.json)."""

from __future__ import annotations

import os
from pathlib import Path

_registered = False


def schema_dir() -> Path:
    """The folder holding schema.usda, generatedSchema.usda and plugInfo.json."""
    env = os.environ.get("IMPRESS_SCHEMA_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    for cand in (here / "schemas", here.parent / "schemas"):
        if (cand / "plugInfo.json").exists():
            return cand
    return here.parent / "schemas"


def register_schemas() -> bool:
    """Register schemas/ with USD's plugin system once; False when no plugInfo.json is there yet."""
    global _registered
    if _registered:
        return True
    path = schema_dir() / "plugInfo.json"
    if not path.exists():
        return False
    from pxr import Plug

    Plug.Registry().RegisterPlugins(str(path.parent))
    _registered = True
    return True
