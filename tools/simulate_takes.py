"""Write a simulated calibration take and main take of a Bandai BVH's performer (the default rig's 16
sensors with MotionStar-like noise, two CyberGloves), ready for `impress calibrate` and `impress ingest`.

    .venv/bin/python tools/simulate_takes.py [BVH] OUT_DIR [--seconds 60] [--no-gloves] [--seed 0]
    .venv/bin/impress calibrate OUT_DIR/calib -o OUT_DIR/cal.json
    .venv/bin/impress ingest OUT_DIR/take --calibration OUT_DIR/cal.json -o OUT_DIR/take.usdc

BVH defaults to the bundled bandai/dataset-1_walk_normal_001.bvh.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from impress import sample_data  # noqa: E402
from impress.capture.simulate import write_demo_takes  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", metavar="[BVH] OUT_DIR")
    ap.add_argument("--seconds", type=float, default=60.0, help="calibration take length (default 60 s)")
    ap.add_argument("--no-gloves", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if len(a.paths) > 2:
        ap.error("give at most a BVH and an output folder")
    bvh = a.paths[0] if len(a.paths) == 2 else sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")
    calib, take = write_demo_takes(a.paths[-1], bvh, calibration_seconds=a.seconds, gloves=not a.no_gloves,
                                   seed=a.seed)
    print(f"{calib}\n{take}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
