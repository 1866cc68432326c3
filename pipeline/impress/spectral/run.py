"""`impress blend`: files in, one capture layer out.

Reads the standard and each comparison (BVH or USD capture layer), analyses each once, synthesises the
weighted blend and writes it as a capture layer whose SkelAnimation carries ImpressionAPI (asset paths
relative to the output's folder, as USD resolves them). Nothing is written when anything fails.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from impress.errors import InputError
from impress.spectral.spectra import analyze
from impress.spectral.synthesis import BlendResult, check_skeleton, synthesize


def parse_mix(text: str) -> tuple[str, float, tuple[int, int] | None]:
    """'PATH=W' or 'PATH=W@START:END' -> (path, weight, frame range or None)."""
    path, sep, rest = text.rpartition("=")
    if not sep or not path:
        raise InputError(f"--mix {text!r}: expected PATH=WEIGHT (e.g. sad.bvh=0.5)")
    weight, _, rng = rest.partition("@")
    try:
        w = float(weight)
    except ValueError:
        raise InputError(f"--mix {text!r}: weight {weight!r} is not a number") from None
    return path, w, parse_range(rng, f"--mix {text!r}") if rng else None


def parse_range(text: str, what: str = "--range") -> tuple[int, int]:
    """'START:END' (frames, END exclusive) -> (start, end)."""
    a, sep, b = text.partition(":")
    try:
        start, end = int(a), int(b)
    except ValueError:
        raise InputError(f"{what}: {text!r} is not START:END in frames") from None
    if not sep or end <= start or start < 0:
        raise InputError(f"{what}: {text!r} is not START:END with 0 <= START < END")
    return start, end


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
) -> BlendResult:
    """Blend `standard` with (path, weight, range) comparisons and write the capture layer `output`."""
    from impress.ingest import load_motion
    from impress.usd.impression import write_blend_layer

    output = Path(output)
    if output.suffix not in (".usda", ".usdc", ".usd"):
        raise InputError(f"output must end in .usdc or .usda, not {output.suffix or 'nothing'!r}", output)
    if not comparisons:
        raise InputError("nothing to blend: give a COMPARISON with -w W, or --mix PATH=W")
    if names is not None and len(names) != len(comparisons):
        raise InputError(f"--names gives {len(names)} names for {len(comparisons)} comparisons")
    std_motion = load_motion(standard, units=units)
    motions = [load_motion(path, units=units) for path, _, _ in comparisons]
    for (path, _, _), m in zip(comparisons, motions, strict=True):  # a wrong skeleton before any analysis
        check_skeleton(std_motion.skeleton, m.skeleton, str(standard), str(path))
    std = analyze(std_motion, cycles=cycles, frame_range=frame_range)
    specs = []
    for i, ((_, w, rng), m) in enumerate(zip(comparisons, motions, strict=True)):
        spec = analyze(m, cycles=cycles, frame_range=rng, name=names[i] if names is not None else None)
        specs.append((spec, w))
    result = synthesize(std, specs, fps=fps, frames=frames, cycles=out_cycles, harmonics=harmonics, loop=loop)
    info = dict(result.info)
    folder = output.parent
    info["standard"] = _relative(standard, folder)
    info["comparisons"] = [_relative(p, folder) for p, _, _ in comparisons]
    write_blend_layer(result.motion, info, output, name=name)
    return BlendResult(result.motion, info)


def summary(result: BlendResult, output: str | os.PathLike) -> str:
    """One line about a blend for the terminal."""
    i = result.info
    mix = ", ".join(f"{n or 'comparison'} {w:+g}" for n, w in zip(i["names"], i["weights"], strict=True))
    ins = ", ".join(f"{f:.3f}" for f in [i["standard_frequency"], *i["comparison_frequencies"]])
    return (
        f"{output}: {i['standard_name'] or 'standard'} with {mix}: {i['frames']} frames at {i['fps']:g} fps, "
        f"{i['output_cycles']:g} cycles at {i['frequency']:.3f} Hz (inputs {ins} Hz), "
        f"{i['harmonics']} harmonics, {i['clamped_samples']} samples clamped, "
        f"periodicity {', '.join(f'{p:.2f}' for p in i['periodicity'])} deg"
        + ("" if i["seamless"] else ", not a seamless loop")
    )
