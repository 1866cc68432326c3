"""Blending files: inputs in (BVH or USD capture layers), one blend layer out (what `impress blend` runs).

Reads the standard and each comparison (BVH or USD capture layer; one on another skeleton retargeted
onto the standard's, impress.usd.retargets.onto_standard), analyses each once, synthesises the
weighted blend and writes it as a capture layer whose SkelAnimation carries ImpressionAPI (asset paths
relative to the output's folder, as USD resolves them). Nothing is written when anything fails.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from impress.errors import InputError
from impress.spectral.spectra import analyze
from impress.spectral.synthesis import BlendResult, check_skeleton, synthesize
from impress.usd.impression import write_blend_layer


def _relative(path: str | os.PathLike, to_dir: Path) -> str:
    try:
        return Path(os.path.relpath(Path(path).resolve(), to_dir.resolve())).as_posix()
    except ValueError:  # another drive
        return Path(path).resolve().as_posix()


def blend_files(
    standard: str | os.PathLike,
    comparisons: Sequence[tuple[str | os.PathLike, float, tuple[int, int] | None]],
    output: str | os.PathLike,
    *,
    units: str = "cm",
    cycles: int = 3,
    frame_range: tuple[int, int] | None = None,
    out_cycles: int | None = None,
    frames: int | None = None,
    harmonics: int | None = None,
    fps: float | None = None,
    loop: bool = True,
    names: Sequence[str] | None = None,
    name: str | None = None,
    map_path: str | os.PathLike | None = None,
    feet: str = "clean",
    feet_joints: Mapping[str, Sequence[str]] | None = None,
) -> BlendResult:
    """Blend `standard` with (path, weight, range) comparisons and write the capture layer `output`. A
    comparison on another skeleton is retargeted onto the standard's first (through MAP.toml `map_path`,
    or the automatic joint match), or refused naming the standard's joints it has no match for. The
    blend's feet are cleaned of footskate unless feet='keep'; its plants are recorded on it either way.
    The feet are found by name, or given (`feet_joints` {'L': [heel, toe], 'R': [...]}, toe optional)."""
    from impress.usd.load import load_motion
    from impress.usd.retargets import onto_standard

    output = Path(output)
    if output.suffix not in (".usda", ".usdc", ".usd"):
        raise InputError(f"output must end in .usdc or .usda, not {output.suffix or 'nothing'!r}", output)
    if not comparisons:
        raise InputError("nothing to blend: give a COMPARISON with -w W, or --mix PATH=W")
    if names is not None and len(names) != len(comparisons):
        raise InputError(f"--names gives {len(names)} names for {len(comparisons)} comparisons")
    std_motion = load_motion(standard, units=units)
    motions = [onto_standard(load_motion(path, units=units), std_motion, str(path), str(standard), map_path,
                             source_path=path, standard_path=standard) for path, _, _ in comparisons]
    for (path, _, _), m in zip(comparisons, motions, strict=True):  # a wrong skeleton before any analysis
        check_skeleton(std_motion.skeleton, m.skeleton, str(standard), str(path))
    std = analyze(std_motion, cycles=cycles, frame_range=frame_range, feet_joints=feet_joints)
    specs = []
    for i, ((_, w, rng), m) in enumerate(zip(comparisons, motions, strict=True)):
        spec = analyze(m, cycles=cycles, frame_range=rng, name=names[i] if names is not None else None,
                       feet_joints=feet_joints)
        specs.append((spec, w))
    result = synthesize(std, specs, fps=fps, frames=frames, cycles=out_cycles, harmonics=harmonics, loop=loop,
                        feet=feet)
    info = dict(result.info)
    folder = output.parent
    info["standard"] = _relative(standard, folder)
    info["comparisons"] = [_relative(p, folder) for p, _, _ in comparisons]
    write_blend_layer(result.motion, info, output, name=name, contacts=result.contacts)
    return BlendResult(result.motion, info, result.contacts)
