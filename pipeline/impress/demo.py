"""`make demo`: the whole pipeline on the bundled real data (impress/data), printing where to look.

  [1] ingest    every bundled BVH take -> a USD capture layer (UsdSkel)
  [2] capture   an emulated stage: a MotionStar (BIRDNET on loopback) and two CyberGloves (on ptys)
                driven by the bundled normal walk, recorded through the real recorder into take folders
  [3] solve     calibrate the joint centres from the range-of-motion take, ingest the performance
  [4] library   the Bandai walks: normal as the standard, sad / happy / angry / tired as impressions at
                four weights and two mixes, blended on a Dask LocalCluster and retargeted onto the
                bundled Cesium Man, with skinned renders at the motion's time, a contact sheet, the
                kinematic features and the review page
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from impress.ingest import ingest
from impress.sample_data import PACKAGE_DATA

BUNDLED = PACKAGE_DATA / "bvh"
WALK = BUNDLED / "bandai" / "dataset-1_walk_normal_001.bvh"


# The length unit of each bundled dataset (see impress/data/README.md): Bandai's BVH are in centimetres;
# CMU's keep the ASF length unit of the original database, 1/0.45 inch.
UNITS = {"bandai": "cm", "cmu": "0.056444"}


def print_licenses() -> None:
    """The bundled data's licenses, before anything is made from it."""
    from impress.sample_data import bundled_licenses

    print("  the bundled motion capture and its licenses (outputs made from it carry them):")
    for lic in bundled_licenses():
        note = " (non-commercial use only)" if "NC" in lic.name else ""
        print(f"    {lic.parent.name:8s} {lic}{note}")
    print("  Bandai Namco Research Motion Dataset: CC BY-NC 4.0, Kobayashi et al., arXiv:2306.08861; "
          "the demo library's licenses/ folder holds a copy")
    print("  the library plays on Cesium Man by Cesium, CC BY 4.0 (Khronos glTF sample; the Cesium logo in its "
          "texture is a trademark of Cesium)")


def step_ingest(out: Path) -> list[Path]:
    """Ingest every bundled BVH into OUT/capture/<name>.usdc."""
    layers = []
    for bvh in sorted(BUNDLED.glob("*/*.bvh")):
        dest = out / "capture" / f"{bvh.stem}.usdc"
        print("  " + ingest(bvh, dest, units=UNITS[bvh.parent.name]))
        layers.append(dest)
    return layers


def step_capture(out: Path, calibration_seconds: float = 20.0, take_seconds: float = 3.0) -> tuple[Path, Path]:
    """Record a calibration take and a performance through the emulated devices into OUT/stage. The
    takes of an earlier demo run there are recorded anew (the recorder refuses a folder that holds one)."""
    from impress.capture.session import emulated_demo_takes
    from impress.formats.bvh import read_bvh

    for name in ("calib", "take"):
        folder = out / "stage" / name
        if (folder / "take.json").is_file() or (folder / "journal" / "session.json").is_file():
            shutil.rmtree(folder)  # a recorder's take folder, and only that
    calib, take = emulated_demo_takes(out / "stage", read_bvh(WALK), calibration_seconds=calibration_seconds,
                                      take_seconds=take_seconds, clock_scale=10.0)
    print(f"  calibration take: {calib}\n  performance take: {take}")
    return calib, take


def step_solve(out: Path, calib: Path, take: Path) -> Path:
    """Calibrate from the range-of-motion take and ingest the performance with that calibration."""
    from impress.solve import calibrate, write_calibration
    from impress.solve.calibration import summary

    cal = calibrate(calib)
    cal_path = write_calibration(cal, out / "stage" / "cal.json")
    print("  " + summary(cal, cal_path).replace("\n", "\n  "))
    dest = out / "capture" / "walk_emulated.usdc"
    print("  " + ingest(take, dest, calibration=cal_path))
    return dest


def step_library(out: Path, workers: int | None = None, fps: int | None = None, size: int | None = None) -> Path:
    """The impression library of the bundled Bandai walks on Cesium Man, rendered and reviewed, with features."""
    from impress.batch import build_demo_library

    return build_demo_library(out / "library", workers=workers, fps=fps, size=size)


def run_demo(output: str | Path, workers: int | None = None, fps: int | None = None,
             size: int | None = None) -> None:
    out = Path(output).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def stage(n: int, what: str) -> None:
        print(f"\n[{n}] {what}  ({time.perf_counter() - t0:.1f} s)", flush=True)

    stage(0, "the bundled data")
    print_licenses()
    stage(1, f"ingest the bundled BVH takes -> {out / 'capture'}")
    step_ingest(out)
    stage(2, "emulated capture: BIRDNET MotionStar on loopback + two CyberGloves on ptys")
    calib, take = step_capture(out)
    stage(3, "solve: joint centres from the calibration take, then the performance's joint angles")
    emulated = step_solve(out, calib, take)
    stage(4, "impression library on Dask: blends on Cesium Man, renders at the motion's time, sheet, features, review")
    root = step_library(out, workers=workers, fps=fps, size=size)
    lib = root.parent
    print(f"\ndemo finished in {time.perf_counter() - t0:.1f} s. Where to look:")
    print(f"  capture layers     {out / 'capture'}   (impress inspect FILE)")
    print(f"  emulated take      {out / 'stage'}   -> {emulated}")
    print(f"  asset root         {root}   (variant set 'impression'; usdview or any USD tool)")
    print(f"  variant layers     {lib / 'variants'}")
    print(f"  features           {lib / 'features.csv'}")
    review = lib / "review" / "index.html"
    if review.exists():
        print(f"  review page        {review}   (open in a browser; no server needed)")
        print(f"  review server      impress review {lib} --serve   (variants in step, notes, ratings)")
