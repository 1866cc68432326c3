"""`make demo`: the pipeline on the bundled real data (tests/data), printing where the outputs are.

Today: every bundled BVH take is ingested into a USD capture layer and summarised. Later stages
(emulated capture -> calibration, the impression library, renders, the review page) are added here as
they land, each in its own step function.
"""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.ingest import ingest

BUNDLED = Path(__file__).resolve().parent.parent / "tests" / "data" / "bvh"


def step_ingest(out: Path) -> list[Path]:
    """Ingest every bundled BVH into OUT/capture/<name>.usdc."""
    layers = []
    for bvh in sorted(BUNDLED.glob("*/*.bvh")):
        dest = out / "capture" / f"{bvh.stem}.usdc"
        print("  " + ingest(bvh, dest, units="cm"))
        layers.append(dest)
    return layers


def run_demo(output: str | Path) -> None:
    out = Path(output).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    print(f"[1] ingest bundled BVH takes -> {out / 'capture'}")
    step_ingest(out)
    print(f"\ndemo finished in {time.perf_counter() - t0:.1f} s; outputs under {out}")
    print(f"  capture layers: {out / 'capture'}  (open with usdview, or `impress inspect FILE`)")
