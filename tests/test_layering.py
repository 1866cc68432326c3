"""The package's layering, read from the source (every import statement, inside functions too).

A module of stage X imports only the shared modules and the stages at or before X on the data flow
(DESIGN.md): formats < capture < solve < characters < spectral < usd < analysis < render < batch <
console. The shared modules (motion, rotations, errors, atomic, outputs, sample_data, _schemas, units) and the
contracts (batch.manifest, library.json's one reader and writer) import only each other. Top-level
glue: ingest.py may import formats, solve and usd; demo.py and cli.py anything; console (the commands,
last on the flow) may import the glue, no stage may. `runtime` (the environment of the Dask workers)
sits with batch: batch and what comes after it may import it.

Where current code breaks a rule, the import is listed in ALLOWED below, each entry naming it; delete
an entry when its import is gone (test_allowlist_is_current fails until you do).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "pipeline" / "impress"
STAGES = ("formats", "capture", "solve", "characters", "spectral", "usd", "analysis", "render", "batch", "console")
# outputs: the file-safety rules every stage and command that writes follows (with atomic, its writes)
SHARED = {"motion", "rotations", "errors", "atomic", "outputs", "sample_data", "_schemas", "units"}
GLUE = {"ingest": {"formats", "solve", "usd"}, "demo": None, "cli": None}  # None: anything
RUNTIME_FROM = STAGES.index("batch")
# Contracts: modules that define a file format other stages read, with no dependency of their own but
# the shared modules. The library manifest (library.json, written by batch) is read by analysis and
# the review page, which come before batch on the flow; its module imports only impress.errors.
CONTRACTS = {"impress.batch.manifest"}

# (importing module, imported module) pairs that break the rules today, to be removed as they are fixed.
ALLOWED: set[tuple[str, str]] = set()  # every import follows the flow; add an entry here only with its reason


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(path: Path, name: str, known: set[str] | None = None) -> set[str]:
    """Every impress module `path` (module `name`) imports: at module level, in functions, under
    TYPE_CHECKING; `from a import b` counts as importing a and a.b. Only modules in `known`
    (default: the package's) are kept."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    known = set(_modules()) if known is None else known
    return {m for m in out if m in known and m != name}


def _place(module: str) -> tuple[str, int | None]:
    """('stage', index) | ('shared', None) | ('glue', None) | ('runtime', None) | ('root', None)."""
    parts = module.split(".")
    if len(parts) == 1:
        return "root", None
    if module in CONTRACTS:
        return "shared", None
    top = parts[1]
    if top in STAGES:
        return "stage", STAGES.index(top)
    if top in SHARED:
        return "shared", None
    if top in GLUE:
        return "glue", None
    if top == "runtime":
        return "runtime", None
    raise AssertionError(f"{module}: not a stage, a shared module or glue; add it to test_layering.py")


def _allowed(importer: str, imported: str) -> bool:
    kind, index = _place(importer)
    target, t_index = _place(imported)
    if target in ("shared", "root"):
        return True  # `import impress` registers the schemas: harmless anywhere
    if kind == "shared":
        return False
    if kind == "glue":
        reach = GLUE[importer.split(".")[1]]
        return reach is None or (target == "stage" and STAGES[t_index] in reach)
    if kind == "runtime":
        return False
    if target == "runtime":
        return kind == "stage" and index >= RUNTIME_FROM
    if target == "glue":
        return kind == "stage" and STAGES[index] == "console"
    return kind == "stage" and t_index <= index


def violations() -> set[tuple[str, str]]:
    out = set()
    for name, path in _modules().items():
        for imported in _imports(path, name):
            if not _allowed(name, imported):
                out.add((name, imported))
    return out


def test_every_module_imports_only_shared_modules_and_stages_up_to_its_own():
    new = sorted(violations() - ALLOWED)
    assert not new, "imports against the data flow (DESIGN.md: a stage imports the stages before it):\n" + "\n".join(
        f"  {a} imports {b}" for a, b in new)


def test_contracts_import_only_shared_modules():
    for name in CONTRACTS:
        got = _imports(_modules()[name], name)
        assert all(_place(m)[0] == "shared" or m == "impress" for m in got), (name, got)


def test_allowlist_is_current():
    fixed = sorted(ALLOWED - violations())
    assert not fixed, "fixed, remove from ALLOWED in test_layering.py: " + ", ".join(f"{a} -> {b}" for a, b in fixed)


def test_the_checker_sees_imports_inside_functions_and_relative_ones(tmp_path):
    mods = _modules()
    assert "impress.capture.emulators.run" in mods and "impress.rotations" in mods
    # capture/session.py imports the simulator inside functions only; the checker sees them.
    assert "impress.capture.simulate" in _imports(mods["impress.capture.session"], "impress.capture.session")
    assert not _allowed("impress.capture.flock", "impress.solve.rig")
    assert not _allowed("impress.rotations", "impress.capture.records")
    assert _allowed("impress.ingest", "impress.usd.skel") and not _allowed("impress.ingest", "impress.render.gl")
    assert _allowed("impress.batch.graph", "impress.runtime") and not _allowed("impress.usd.skel", "impress.runtime")
    fake = tmp_path / "impress" / "capture" / "x.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("def f():\n    from ..solve import rig\n    from . import simulate\n")
    want = {"impress.solve", "impress.solve.rig", "impress.capture", "impress.capture.simulate"}
    assert _imports(fake, "impress.capture.x", known=want | {"impress.usd"}) == want


def _closure(start: str) -> set[str]:
    """Every impress module reachable from `start` through imports (function-level ones included)."""
    mods = _modules()
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(_imports(mods[m], m))
        parts = m.split(".")
        todo.extend(".".join(parts[:k]) for k in range(2, len(parts)))  # importing a.b.c runs a.b first
    return seen


def test_the_recorder_does_not_import_the_simulator_or_the_emulators():
    reach = _closure("impress.capture.recorder")
    assert not {m for m in reach if m == "impress.capture.simulate" or m.startswith("impress.capture.emulators")}, reach
    assert not {m for m in reach if _place(m)[0] == "stage" and _place(m)[1] > STAGES.index("capture")}
    # and in a real interpreter, with everything the recording path imports at module level
    code = ("import sys, impress.capture.recorder, impress.capture.session, impress.console.capture; "
            "print(sorted(m for m in sys.modules if m.startswith('impress.')))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "impress.capture.simulate" not in loaded and "impress.solve" not in loaded, loaded


def test_session_imports_the_simulator_only_in_its_emulation_functions():
    """`impress capture` (console/capture.py) records through the recorder and prints session.summary:
    neither that path nor session's module-level imports reach the simulator."""
    path = _modules()["impress.capture.session"]
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            assert "simulate" not in ast.unparse(node), ast.unparse(node)
        if isinstance(node, ast.FunctionDef) and node.name == "summary":
            assert "simulate" not in ast.unparse(node), node.name
    command = _imports(_modules()["impress.console.capture"], "impress.console.capture")
    assert not {m for m in command if "simulate" in m or "emulators" in m}, command


def test_emulators_reach_no_later_stage():
    for name in [m for m in _modules() if m.startswith("impress.capture.emulators")]:
        later = {m for m in _closure(name) if _place(m)[0] in ("stage", "glue")
                 and (_place(m)[0] == "glue" or _place(m)[1] > STAGES.index("capture"))}
        assert not later, f"{name} reaches {sorted(later)}"


def test_the_rig_sensor_names_live_in_the_rig_toml_only():
    """No module spells a sensor of the default rig (the rig TOML is their one source): only names that
    are also the rig's joints (pelvis) or plain words (head) may appear."""
    from impress.formats.rig import default_rig

    rig = default_rig()
    names = set(rig.address_order) - {j.name for j in rig.joints} - {"head"}
    spelled = {(name, node.value) for name, path in _modules().items() for node in ast.walk(ast.parse(path.read_text()))
               if isinstance(node, ast.Constant) and node.value in names}
    assert not spelled, spelled


def test_scipy_rotations_only_inside_the_rotations_module():
    """The rotation maths has one home: no other module uses scipy's Rotation (motion.py hands a
    Motion's rotations to scipy on request, which is interop, not maths)."""
    users = set()
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("scipy.spatial"):
                users.add(name)
    assert users <= {"impress.rotations", "impress.motion"}, users
