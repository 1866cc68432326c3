"""`impress blend`: interpolate / extrapolate motions in the frequency domain -> one capture layer."""

from __future__ import annotations

import argparse

from impress.console.options import USD_OUTPUTS, add_units, finite_float, frame_rate, positive_int

HELP = "interpolate/extrapolate motions in the frequency domain -> capture layer"
DESCRIPTION = ("Blend a standard motion with comparison motions: F = F_std + sum w_i (F_i - F_std) per harmonic "
               "(amplitudes and wrapped phases apart), fundamental frequency too. Inputs are BVH files or USD "
               "capture layers; a comparison on another skeleton is retargeted onto the standard's first.")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("standard", metavar="STANDARD", help="the standard motion (BVH or USD capture layer)")
    p.add_argument("comparison", metavar="COMPARISON", nargs="?", help="one comparison motion (with -w)")
    p.add_argument("-w", "--weight", type=finite_float, help="weight of COMPARISON (0 = standard, 1 = comparison, "
                   "<0 or >1 extrapolate)")
    p.add_argument("--mix", action="append", default=[], metavar="PATH=W[@START:END]",
                   help="a comparison and its weight (repeatable), optionally with its own frame range")
    p.add_argument("-o", "--output", required=True, help="OUT.usdc or OUT.usda")
    p.add_argument("--cycles", type=positive_int, default=3, help="cycles to select in every input (default 3); "
                   "the output loops as many unless --out-cycles or --frames")
    p.add_argument("--range", dest="frame_range", metavar="START:END",
                   help="frames of the standard to select the cycles from (END exclusive)")
    p.add_argument("--out-cycles", type=positive_int, help="cycles in the output loop")
    p.add_argument("--frames", type=positive_int, help="frames in the output, at the exact blended tempo (a "
                   "seamless loop only when they hold whole windows; --out-cycles makes one)")
    p.add_argument("--clip", action="store_true", help="no loop: the exact blended tempo and each window's own "
                   "drift (reproduces the inputs' frames at weight 0 or 1)")
    p.add_argument("--harmonics", type=positive_int, help="keep harmonics 1..H of the fundamental (default all)")
    p.add_argument("--feet", choices=("clean", "keep"), default="clean",
                   help="clean: hold the feet on the plants blended from the inputs (footskate cleanup, the "
                   "default); keep: the blend exactly as synthesised (its plants still recorded)")
    p.add_argument("--foot-joints", nargs=2, metavar="SIDE=HEEL[,TOE]", help="the feet's joints, e.g. "
                   "L=Foot_L,Toes_L R=Foot_R,Toes_R (default: found by name; a foot given without a toe is "
                   "planted by its heel alone)")
    p.add_argument("--fps", type=frame_rate, help="output frame rate (default the standard's)")
    p.add_argument("--names", nargs="+", metavar="NAME", help="impression name of each comparison (default: stems)")
    p.add_argument("--name", help="asset name: the SkelRoot prim's name (default: the output's stem)")
    p.add_argument("--map", metavar="MAP.toml", help="joint map for comparisons on another skeleton ([joints] "
                   "\"STANDARD JOINT\" = \"COMPARISON JOINT\" lines; default: matched automatically): they are "
                   "retargeted onto the standard's skeleton before blending")
    add_units(p)
    p.add_argument("--json", action="store_true", help="print the blend's facts as JSON")


def parse_foot_joints(items: list[str] | None) -> dict[str, list[str]] | None:
    """['L=Foot_L,Toes_L', 'R=Foot_R'] -> {'L': ['Foot_L', 'Toes_L'], 'R': ['Foot_R']} (None for none)."""
    from impress.errors import InputError

    if not items:
        return None
    out: dict[str, list[str]] = {}
    for text in items:
        side, sep, joints = text.partition("=")
        names = [n.strip() for n in joints.split(",")]
        if not sep or not side.strip() or not 1 <= len(names) <= 2 or not all(names):
            raise InputError(f"--foot-joints {text!r}: expected SIDE=HEEL or SIDE=HEEL,TOE (e.g. L=Foot_L,Toes_L)")
        if side.strip() in out:
            raise InputError(f"--foot-joints: the {side.strip()} foot is given twice")
        out[side.strip()] = names
    return out


def parse_mix(text: str) -> tuple[str, float, tuple[int, int] | None]:
    """'PATH=W' or 'PATH=W@START:END' -> (path, weight, frame range or None)."""
    import math

    from impress.errors import InputError

    path, sep, rest = text.rpartition("=")
    if not sep or not path:
        raise InputError(f"--mix {text!r}: expected PATH=WEIGHT (e.g. sad.bvh=0.5)")
    weight, _, rng = rest.partition("@")
    try:
        w = float(weight)
    except ValueError:
        raise InputError(f"--mix {text!r}: weight {weight!r} is not a number") from None
    if not math.isfinite(w):
        raise InputError(f"--mix {text!r}: weight {weight!r} is not a finite number")
    return path, w, parse_range(rng, f"--mix {text!r}") if rng else None


def parse_range(text: str, what: str = "--range") -> tuple[int, int]:
    """'START:END' (frames, END exclusive) -> (start, end)."""
    from impress.errors import InputError

    a, sep, b = text.partition(":")
    try:
        start, end = int(a), int(b)
    except ValueError:
        raise InputError(f"{what}: {text!r} is not START:END in frames") from None
    if not sep or end <= start or start < 0:
        raise InputError(f"{what}: {text!r} is not START:END with 0 <= START < END")
    return start, end


def summary(info: dict, output: str) -> str:
    """One line about a blend for the terminal."""
    mix = ", ".join(f"{n or 'comparison'} {w:+g}" for n, w in zip(info["names"], info["weights"], strict=True))
    ins = ", ".join(f"{f:.3f}" for f in [info["standard_frequency"], *info["comparison_frequencies"]])
    return (
        f"{output}: {info['standard_name'] or 'standard'} with {mix}: {info['frames']} frames at {info['fps']:g} "
        f"fps, {info['output_cycles']:g} cycles at {info['frequency']:.3f} Hz (inputs {ins} Hz), "
        f"{info['harmonics']} harmonics, {info['clamped_samples']} samples clamped, "
        f"periodicity {', '.join(f'{p:.2f}' for p in info['periodicity'])} deg"
        + ("" if info["seamless"] else ", not a seamless loop")
        + _feet_summary(info)
    )


def _feet_summary(info: dict) -> str:
    done = info.get("feet_cleanup")
    if info.get("feet") == "keep" or not done:
        return ", feet as synthesised" if info.get("contacts") else ""
    return (f", feet held on {done['plants']} plants ({info['contacts']} timing, root lowered up to "
            f"{100 * done['root_lowered_m']:.1f} cm)")


def main(a: argparse.Namespace) -> int:
    import json

    from impress.errors import InputError
    from impress.usd.blends import blend_files

    comps = [parse_mix(m) for m in a.mix]
    if a.comparison is not None:
        if a.weight is None:
            raise InputError("COMPARISON needs its weight: -w W")
        comps.insert(0, (a.comparison, a.weight, None))
    elif a.weight is not None:
        raise InputError("-w W needs a COMPARISON (or use --mix PATH=W)")
    rng = parse_range(a.frame_range) if a.frame_range else None
    from impress.outputs import OutputPlan

    plan = OutputPlan(inputs=[a.standard, *(c[0] for c in comps), *([a.map] if a.map else [])])
    plan.file(a.output, "-o", USD_OUTPUTS)
    with plan.protected():
        result = blend_files(a.standard, comps, a.output, units=a.units, cycles=a.cycles, frame_range=rng,
                             out_cycles=a.out_cycles, frames=a.frames, harmonics=a.harmonics, fps=a.fps,
                             loop=not a.clip, names=a.names, name=a.name, map_path=a.map, feet=a.feet,
                             feet_joints=parse_foot_joints(a.foot_joints))
    print(json.dumps(result.info, indent=1) if a.json else summary(result.info, a.output))
    return 0
