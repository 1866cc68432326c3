"""The review page of a library: one static HTML file that opens from disk with no server and no script.

    write_review("walker/", "walker/review/")   ->  walker/review/index.html

It reads LIBRARY_DIR/library.json through impress.batch.manifest (the library contract) and shows:
* the contact sheet (rows = impressions, columns = weights with w = 0 the standard, as the paper's
  Figure 5; then a row of the mixes),
* every variant's preview as an animated GIF playing at the motion's own time (its review sequence,
  impress.render.sequences: the library's renders when it made them, else rendered here), or with
  `steps` a turntable of that many camera steps over the whole variant (LIBRARY_DIR/renders/<variant>.gif
  when the library has it, copied; else rendered here),
* per impression, the joint-angle plot of standard, comparison and blends over one cycle (Figure 6),
* a table of the variants' metadata (impression, weight, fundamental frequency, clamped samples...).
Every image lives under the review folder and is referenced by a relative path.
"""

from __future__ import annotations

import html
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from impress.atomic import atomic_path, write_text_atomic
from impress.batch.manifest import Library, Variant, read_library
from impress.errors import InputError
from impress.motion import Motion


def sheet_grid(lib: Library) -> tuple[list[str], list[float], list[list[Variant | None]]]:
    """Rows (impressions, in library order, then the mixes), columns (weights, ascending, 0 among them
    when the library has a standard) and the variant of each cell.

    A cell holds the impression variant of that weight; weight 0 is the standard itself when the
    library has no explicit 0 variant of that impression. The mixes fill rows labelled "mixes" (as
    many as they need), one per cell from the left."""
    singles = [v for v in lib.variants if v.kind != "mix" and v.impression is not None and v.weight is not None]
    rows: list[str] = []
    for v in singles:
        if v.impression not in rows:
            rows.append(v.impression)
    standard = lib.variant("standard")
    cols = sorted({v.weight for v in singles} | ({0.0} if standard is not None and singles else set()))
    grid = []
    for imp in rows:
        cells: list[Variant | None] = []
        for w in cols:
            cell = next((v for v in singles if v.impression == imp and v.weight == w), None)
            if cell is None and w == 0.0 and standard is not None:
                cell = standard
            cells.append(cell)
        grid.append(cells)
    if not rows and standard is not None:  # a library of the standard (and mixes) only
        rows, cols, grid = ["standard"], [0.0], [[standard]]
    mixes = [v for v in lib.variants if v.kind == "mix"]
    width = max(1, len(cols))
    for k in range(0, len(mixes), width):
        part: list[Variant | None] = list(mixes[k:k + width])
        rows.append("mixes")
        grid.append(part + [None] * (width - len(part)))
    return rows, cols, grid


def weight_label(w: float) -> str:
    return f"w = {signed_weight(w)}"


def signed_weight(w: float) -> str:
    """A weight as the page shows it: with its sign and at least two decimals (+0.50, -1.00), and every
    further digit a finer weight has (+0.125), so that no two weights of a library read alike."""
    text = f"{w:+.2f}"
    if float(text) != w:
        from decimal import Decimal

        text = f"{Decimal(repr(float(w))):+f}"
    return text


def write_review(library_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None, *,
                 size: int | tuple[int, int] = 256, steps: int | None = None, gif_fps: float = 10.0,
                 joints: Sequence[str] | None = None, strips: bool = False, fps: float | None = None,
                 camera: str | None = None, follow: bool | None = None) -> Path:
    """Write the review page of the library at library_dir into out_dir (default LIBRARY_DIR/review):
    index.html, sheet.png, turntables/<variant>.gif, stills/<variant>.png, plots/<impression>.png.
    The previews (turntables/<variant>.gif) play at the motion's own time: each variant's review
    sequence (impress.render.sequences: the library's, else rendered here at `size`, `fps`, from
    `camera`, following or not, under sequences/). With `steps`: turntables of that many camera
    positions instead, those the library rendered (renders/<variant>.gif) reused. strips: sheet cells
    are strips of four key poses over one cycle (strips/<variant>.png) instead of one still. Returns
    the path of index.html."""
    from impress.render.plots import busiest_joints, plot_joint_angles
    from impress.render.sheet import contact_sheet
    from impress.render.turntable import Turntable, key_pose_strip, parse_size
    from impress.usd.skel import read_capture_layer

    lib = read_library(library_dir)
    out = Path(out_dir) if out_dir is not None else lib.dir / "review"
    width, height = parse_size(size)
    motions: dict[str, Motion] = {}
    for v in lib.variants:
        layer = lib.layer_path(v)
        if not layer.is_file():
            raise InputError(f"variant {v.name!r}: no layer {v.layer}", lib.path, "variants")
        motions[v.name] = read_capture_layer(layer)

    sequences = None
    if steps is None:  # previews at the motion's own time: the review sequences (rendered where missing)
        from impress.render.sequences import review_sequences

        if strips:
            from impress.render import gl

            gl.shared_renderer(width, height)
        sequences = review_sequences(lib, out, size=(width, height), fps=fps, camera=camera, follow=follow)
    missing = [v for v in lib.variants if not ((lib.dir / "renders" / f"{v.name}.gif").is_file()
                                               and (lib.dir / "renders" / v.name / "frame_0000.png").is_file())]
    if sequences is None and (missing or strips):  # a GL context first: without one, fail before writing anything
        from impress.render import gl

        gl.shared_renderer(width, height)
    for sub in ("turntables", "stills", "plots"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    from impress.render.images import write_gif

    for v in lib.variants:
        gif = out / "turntables" / f"{v.name}.gif"
        still = out / "stills" / f"{v.name}.png"
        if sequences is not None:
            seq = sequences[v.name]
            _copy(seq.frame_path(0), still)
            if seq.preview is not None:
                _copy(seq.preview, gif)
            continue
        rendered_gif = lib.dir / "renders" / f"{v.name}.gif"
        rendered_still = lib.dir / "renders" / v.name / "frame_0000.png"
        if rendered_gif.is_file():
            _copy(rendered_gif, gif)
        if rendered_still.is_file():
            _copy(rendered_still, still)
        if rendered_gif.is_file() and rendered_still.is_file():
            continue
        meta = {"library": lib.name, "variant": v.name, "impressions": v.impressions, "weights": v.weights}
        shown, skins = _figure(lib, v, motions[v.name])
        with Turntable(shown, size=(width, height), steps=steps, skins=skins) as tt:  # the thread's shared renderer
            frames = [tt.render(k)[0] for k in range(tt.steps)]
            if not rendered_still.is_file():
                _write_still(still, frames[0], {**meta, **tt.step_meta(0)})
        if not rendered_gif.is_file():
            write_gif(gif, frames, gif_fps, meta=meta)

    rows, cols, grid = sheet_grid(lib)
    cell_size = (min(width, 256), min(height, 256))
    cell_dir = "stills"
    if strips:
        cell_dir = "strips"
        cell_h = min(height, 192)
        cell_size = (4 * (cell_h * 4 // 5), cell_h)
        for v in {v.name: v for row in grid for v in row if v is not None}.values():
            shown, skins = _figure(lib, v, motions[v.name])
            key_pose_strip(shown, out / "strips" / f"{v.name}.png", size=(cell_size[0] // 4, cell_h),
                           cycle_s=_cycle(v), meta={"library": lib.name, "variant": v.name, "weights": v.weights},
                           skins=skins)
    cells = [[(out / cell_dir / f"{v.name}.png", _cell_label(v)) if v is not None else None for v in row]
             for row in grid]
    contact_sheet(cells, out / "sheet.png", row_labels=rows, col_labels=[weight_label(w) for w in cols],
                  title=f"{lib.name}: impressions x weights", cell_size=cell_size)

    plots = _plots(lib, motions, out / "plots", joints, busiest_joints, plot_joint_angles)
    features = _features_plot(lib, out / "plots" / "features.png")
    feet = _features_plot(lib, out / "plots" / "feet.png", feet=True)
    page = out / "index.html"
    write_text_atomic(page, _html(lib, out, rows, cols, grid, plots, features, feet, sequences))
    return page


def _figure(lib: Library, v: Variant, motion: Motion) -> tuple[Motion, list]:
    from impress.render.sequences import figure_of

    return figure_of(lib, v, motion)


def _features_plot(lib: Library, png: Path, feet: bool = False) -> Path | None:
    """The library's kinematic features (LIBRARY_DIR/features.json, impress.analysis) against weight, one
    line per impression with the standard and the originals marked (with `feet`, those of its feet on the
    ground: skating, plant slide, floor penetration, duty factor); None when the table is not there."""
    table = lib.dir / "features.json"
    if not table.is_file():
        return None
    from impress.analysis import FEET_FEATURES, plot_features_vs_weight, read_table

    rows = read_table(table)
    if feet:
        wanted = [f for f in FEET_FEATURES if any(f in r for r in rows)]
        if not wanted:
            return None
        return plot_features_vs_weight(rows, wanted, png, title=f"{lib.name}: feet on the ground against weight")
    return plot_features_vs_weight(rows, None, png, title=f"{lib.name}: features against weight")


def _copy(src: Path, dest: Path) -> None:
    with atomic_path(dest) as tmp:
        shutil.copyfile(src, tmp)


def _write_still(path: Path, rgb: np.ndarray, meta: Mapping[str, Any]) -> None:
    from impress.render.images import write_png

    write_png(path, rgb[..., :3], meta)


def _cell_label(v: Variant) -> str:
    if v.kind == "standard" or v.name == "standard":
        return "standard"
    return f"{v.name}  ({weight_label(v.weight)})" if v.weight is not None else v.name


def _plots(lib: Library, motions: Mapping[str, Motion], plot_dir: Path, joints, busiest, plot) -> list[dict]:
    """One Figure-6 plot per impression: standard, comparison (weight 1), and the other weights."""
    standard = lib.variant("standard")
    base = motions[standard.name] if standard else next(iter(motions.values()))
    joints = list(joints) if joints else busiest(base, 4)
    out = []
    impressions = []
    for v in lib.variants:
        if v.kind != "mix" and v.impression and v.impression not in impressions:
            impressions.append(v.impression)
    for imp in impressions:
        mine = sorted((v for v in lib.variants if v.impression == imp and v.weight is not None and v.kind != "mix"),
                      key=lambda v: v.weight)
        series, roles, cycles = [], [], {}
        if standard is not None:
            series.append(("standard", motions[standard.name]))
            roles.append("standard")
            cycles["standard"] = _cycle(standard)
        comparison = next((v for v in mine if abs(v.weight - 1.0) < 1e-9), None)
        if comparison is not None:
            label = f"{imp} (w = 1, comparison)"
            series.append((label, motions[comparison.name]))
            roles.append("comparison")
            cycles[label] = _cycle(comparison)
        for v in mine:
            if v is comparison or (standard is not None and v.name == standard.name):
                continue
            label = f"{v.name} ({weight_label(v.weight)})"
            series.append((label, motions[v.name]))
            roles.append("blend")
            cycles[label] = _cycle(v)
        path = plot_dir / f"{_slug(imp)}.png"
        plot(series, joints, path, cycles=cycles if all(cycles.values()) else None, roles=roles,
             title=f"{lib.name}: {imp} - joint angles over one cycle")
        out.append({"impression": imp, "path": path, "joints": joints})
    return out


def _cycle(v: Variant) -> float | None:
    hz = v.info.get("fundamental_hz")
    try:
        hz = float(hz)
    except (TypeError, ValueError):
        return None
    return 1.0 / hz if hz > 0 else None


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text) or "plot"


CSS = """
body{font-family:system-ui,sans-serif;background:#1c1d21;color:#e6e6e6;margin:24px;}
h1{font-size:22px;margin:0 0 4px} h2{font-size:17px;margin:28px 0 10px;border-bottom:1px solid #444}
.facts{color:#a9abb3;font-size:13px} img{display:block;max-width:100%;background:#111}
.grid{display:flex;flex-wrap:wrap;gap:12px} figure{margin:0;background:#26282e;padding:6px;border-radius:4px}
figcaption{font-size:12px;padding-top:4px;color:#cfd1d6}
table{border-collapse:collapse;font-size:13px} th,td{padding:4px 10px;border-bottom:1px solid #3a3c42;text-align:left}
td.n{text-align:right;font-variant-numeric:tabular-nums} a{color:#8ab4f8}
"""


def _html(lib: Library, out: Path, rows, cols, grid, plots: list[dict], features: Path | None = None,
          feet: Path | None = None, sequences: Mapping[str, Any] | None = None) -> str:
    e = html.escape

    def rel(p: Path) -> str:
        return e(Path(os.path.relpath(p, out)).as_posix(), quote=True)

    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        '<link rel="icon" href="data:,">',
        f"<title>{e(lib.name)} - impress review</title><style>{CSS}</style></head><body>",
        f"<h1>{e(lib.name)}</h1>",
        f'<p class="facts">{len(lib.variants)} variants &middot; root {e(lib.root)} &middot; '
        f"units {e(str(lib.doc.get('units', '')))} &middot; spec {e(str(lib.doc.get('spec', '')))}</p>",
    ]
    inputs = lib.doc.get("inputs") or {}
    if isinstance(inputs, dict) and inputs:
        parts.append('<p class="facts">inputs: ' + ", ".join(
            f"{e(str(k))} = {e(str((v or {}).get('path', '')) if isinstance(v, dict) else str(v))}"
            for k, v in inputs.items()) + "</p>")
    parts += ["<h2>Contact sheet</h2>",
              f'<img id="sheet" src="{rel(out / "sheet.png")}" alt="contact sheet of {e(lib.name)}">',
              "<h2>Turntables</h2>"]
    if sequences is not None:
        parts.append('<p class="facts">each plays at the motion&#39;s own time (the review server, '
                     "<code>impress review --serve</code>, plays them in step, frame by frame)</p>")
    parts.append('<div class="grid">')
    for v in lib.variants:
        src = rel(out / "turntables" / (v.name + ".gif"))
        caption = _cell_label(v)
        seq = sequences.get(v.name) if sequences is not None else None
        if seq is not None:
            cycles = f", {seq.cycles} cycles" if seq.cycles else ""
            caption += f" \u00b7 {seq.duration_s:.2f} s{cycles}"
        parts.append(f'<figure><img src="{src}" alt="turntable of {e(v.name)}" width="256">'
                     f"<figcaption>{e(caption)}</figcaption></figure>")
    parts.append("</div>")
    if plots:
        parts.append("<h2>Joint angles over one cycle</h2>")
        for p in plots:
            parts.append(f'<figure><img src="{rel(p["path"])}" alt="joint angles, {e(p["impression"])}">'
                         f'<figcaption>{e(p["impression"])}: {e(", ".join(p["joints"]))}</figcaption></figure>')
    if features is not None:
        parts += ["<h2>Features against weight</h2>",
                  f'<p class="facts">from {e(rel(lib.dir / "features.csv"))}: how far each impression moves a '
                  "feature, and how far extrapolation takes it beyond the originals</p>",
                  f'<img id="features" src="{rel(features)}" alt="kinematic features against weight">']
    if feet is not None:
        parts += ['<p class="facts">feet on the ground: skating (GMD- and HUMOS-style shares), how far the '
                  "plants slide, how deep the feet sink below the floor, and how each impression steps</p>",
                  f'<img id="feet" src="{rel(feet)}" alt="skating, plant slide and floor penetration against weight">']
    parts += ["<h2>Variants</h2>", "<table><thead><tr>"]
    heads = ["variant", "kind", "impression", "weight", "fundamental (Hz)", "standard (Hz)", "frames", "fps",
             "clamped", "layer"]
    parts.append("".join(f"<th>{h}</th>" for h in heads) + "</tr></thead><tbody>")
    for v in lib.variants:
        i = v.info
        cells = [e(v.name), e(v.kind), e(", ".join(v.impressions)), e(", ".join(signed_weight(w) for w in v.weights)),
                 _num(i.get("fundamental_hz"), 3), _num(i.get("fundamental_hz_standard"), 3), _num(i.get("frames"), 0),
                 _num(i.get("fps"), 2), _num(i.get("clamped"), 0)]
        tds = "".join(f'<td class="n">{c}</td>' if k >= 4 else f"<td>{c}</td>" for k, c in enumerate(cells))
        layer = f'<td><a href="{rel(lib.layer_path(v))}">{e(v.layer)}</a></td>'
        parts.append(f"<tr>{tds}{layer}</tr>")
    parts += ["</tbody></table>", "</body></html>", ""]
    return "\n".join(parts)


def _num(value: Any, digits: int) -> str:
    if value is None or value == "":
        return ""
    try:
        return f"{float(value):.{digits}f}"
    except (TypeError, ValueError):
        return html.escape(str(value))
