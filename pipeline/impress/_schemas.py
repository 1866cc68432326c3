"""Registration of the project's codeless USD schemas (the `impress.schemas` package data).

The schemas ship inside the wheel (pyproject.toml maps the checkout's top-level schemas/ folder onto the
package `impress.schemas`), so an installed impress registers them from site-packages wherever it runs;
IMPRESS_SCHEMA_DIR points at another folder holding a plugInfo.json (a studio's patched copy).
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

from impress.errors import InputError

_registered = False
_PLUGIN_PATH = "PXR_PLUGINPATH_NAME"  # USD's own search path for plugInfo.json files


def schema_dir() -> Path:
    """The folder holding schema.usda, generatedSchema.usda and plugInfo.json."""
    env = os.environ.get("IMPRESS_SCHEMA_DIR")
    if env:
        return Path(env)
    spec = importlib.util.find_spec("impress.schemas")
    if spec is None or not spec.submodule_search_locations:
        return Path(__file__).resolve().parent / "schemas"  # where a wheel puts it
    return Path(next(iter(spec.submodule_search_locations)))


def register_schemas() -> bool:
    """Register the schemas with USD's plugin system, once, before any stage opens (the schema registry
    is built once per process); False when there is no plugInfo.json to register.

    Before USD is loaded this costs nothing: the folder goes on PXR_PLUGINPATH_NAME, which USD's plugin
    registry reads when it starts (so `impress --help` does not load USD). Once pxr is loaded, the
    folder is registered with Plug directly."""
    global _registered
    if _registered:
        return True
    path = schema_dir() / "plugInfo.json"
    if not path.is_file():
        return False
    if "pxr.Plug" not in sys.modules:
        paths = [p for p in os.environ.get(_PLUGIN_PATH, "").split(os.pathsep) if p]
        if str(path.parent) not in paths:
            os.environ[_PLUGIN_PATH] = os.pathsep.join([str(path.parent), *paths])
    else:
        from pxr import Plug

        Plug.Registry().RegisterPlugins(str(path.parent))
    _registered = True
    return True


def require_schema(name: str) -> None:
    """InputError (one line, with the fix) unless USD knows the applied API schema `name`."""
    register_schemas()
    from pxr import Usd

    if Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(name) is not None:
        return
    from pxr import Plug

    where = schema_dir() / "plugInfo.json"
    if Plug.Registry().GetPluginWithName("impress") is not None:
        raise InputError(f"USD schema {name} is registered, but USD built its schema registry before that (a "
                         "stage was opened before `import impress`): import impress before opening any stage")
    raise InputError(f"USD schema {name} is not available ({where} not found): reinstall impress, or set "
                     "IMPRESS_SCHEMA_DIR to a folder holding its plugInfo.json")
