"""Contact sheets like the paper's Figure 5: a grid of stills (rows = impressions, columns = weights),
each with its label, drawn with OpenImageIO (images fitted into cells, text in its bundled DroidSans).

The grid itself (rows, columns, every label, which cell holds which file) is also written into the
sheet's metadata as `impress:sheet`, so a tool (or a test) can check the picture against the library.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from impress.errors import InputError
from impress.render.images import write_png

Cell = tuple[str | os.PathLike, str] | None
BG = (0.11, 0.115, 0.13)
PANEL = (0.16, 0.17, 0.20)
TEXT = (0.92, 0.92, 0.92)
DIM = (0.62, 0.64, 0.68)
FONT = "DroidSans"
FONT_BOLD = "DroidSans-Bold"


def layout(rows: int, cols: int, cell: tuple[int, int], *, label_px: int, row_label_w: int, title: bool,
           col_labels: bool, margin: int = 12, gap: int = 8) -> dict:
    """Pixel geometry of a sheet: where cell (r, c)'s image and caption go, and the sheet's size."""
    cw, ch = cell
    cap = label_px + 10
    top = margin + (int(label_px * 1.6) + gap if title else 0) + (label_px + gap if col_labels else 0)
    left = margin + (row_label_w + gap if row_label_w else 0)
    pitch_x, pitch_y = cw + gap, ch + cap + gap
    width = left + cols * pitch_x - gap + margin
    height = top + rows * pitch_y - gap + margin
    return {"width": width, "height": height, "top": top, "left": left, "pitch": (pitch_x, pitch_y),
            "caption": cap, "cell": (cw, ch), "margin": margin, "gap": gap}


def contact_sheet(cells: Sequence[Sequence[Cell]], out_path: str | os.PathLike, *,
                  row_labels: Sequence[str] | None = None, col_labels: Sequence[str] | None = None,
                  title: str | None = None, cell_size: tuple[int, int] = (256, 256), label_px: int = 15) -> Path:
    """Draw `cells` (rows x cols of (image path, label), None for an empty cell) into the PNG out_path.

    Each image is fitted into cell_size keeping its aspect; its label is drawn under it. row_labels go
    at the left of each row, col_labels over each column, title on top. InputError when an image
    cannot be read. Returns out_path."""
    import OpenImageIO as oiio
    from OpenImageIO import ImageBufAlgo as iba

    rows = len(cells)
    cols = max((len(r) for r in cells), default=0)
    if rows == 0 or cols == 0:
        raise InputError("a contact sheet needs at least one cell", out_path)
    if row_labels is not None and len(row_labels) != rows:
        raise ValueError(f"{len(row_labels)} row labels for {rows} rows")
    if col_labels is not None and len(col_labels) != cols:
        raise ValueError(f"{len(col_labels)} column labels for {cols} columns")
    row_w = 0
    if row_labels:
        row_w = max(_text_width(t, label_px + 1, FONT_BOLD) for t in row_labels) + 4
    geo = layout(rows, cols, cell_size, label_px=label_px, row_label_w=row_w, title=bool(title),
                 col_labels=bool(col_labels))
    sheet = oiio.ImageBuf(oiio.ImageSpec(geo["width"], geo["height"], 3, oiio.FLOAT))
    iba.fill(sheet, BG)
    m, gap = geo["margin"], geo["gap"]
    y = m
    if title:
        iba.render_text(sheet, m, y + int(label_px * 1.2), title, int(label_px * 1.3), FONT_BOLD, TEXT)
        y += int(label_px * 1.6) + gap
    cw, ch = geo["cell"]
    px, py = geo["pitch"]
    if col_labels:
        for c, text in enumerate(col_labels):
            x = geo["left"] + c * px + cw // 2
            iba.render_text(sheet, x, y + label_px - 2, text, label_px, FONT_BOLD, DIM, alignx="center")
    grid = []
    for r, row in enumerate(cells):
        top = geo["top"] + r * py
        if row_labels:
            iba.render_text(sheet, m, top + ch // 2 + label_px // 2, row_labels[r], label_px + 1, FONT_BOLD, TEXT)
        grid_row = []
        for c in range(cols):
            cell = row[c] if c < len(row) else None
            left = geo["left"] + c * px
            iba.fill(sheet, PANEL, oiio.ROI(left, left + cw, top, top + ch + geo["caption"]))
            if cell is None:
                grid_row.append(None)
                continue
            path, label = cell
            _paste_fitted(sheet, Path(path), left, top, cw, ch)
            iba.render_text(sheet, left + 6, top + ch + label_px + 2, _fit_text(label, cw - 10, label_px),
                            label_px, FONT, TEXT)
            grid_row.append({"image": str(path), "label": str(label)})
        grid.append(grid_row)
    pixels = (np.clip(sheet.get_pixels(oiio.FLOAT), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    meta = {"sheet": {"rows": rows, "cols": cols, "row_labels": list(row_labels or []),
                      "col_labels": list(col_labels or []), "title": title or "", "cells": grid,
                      "geometry": {k: v for k, v in geo.items()}}}
    return write_png(out_path, pixels, meta)


def _paste_fitted(sheet, path: Path, left: int, top: int, w: int, h: int) -> None:
    import OpenImageIO as oiio
    from OpenImageIO import ImageBufAlgo as iba

    src = oiio.ImageBuf(str(path))
    if src.has_error or not src.init_spec(str(path)) or src.spec().width == 0:
        raise InputError(f"cannot read image for the contact sheet: {src.geterror().strip()}", path)
    spec = src.spec()
    scale = min(w / spec.width, h / spec.height)
    fw, fh = max(1, int(round(spec.width * scale))), max(1, int(round(spec.height * scale)))
    fitted = iba.resize(src, roi=oiio.ROI(0, fw, 0, fh, 0, 1, 0, 3)) if (fw, fh) != (spec.width, spec.height) \
        else src
    if fitted.has_error:
        raise InputError(f"cannot read image for the contact sheet: {fitted.geterror().strip()}", path)
    rgb = fitted.get_pixels(oiio.FLOAT)[..., :3]
    x0, y0 = left + (w - fw) // 2, top + (h - fh) // 2
    sheet.set_pixels(oiio.ROI(x0, x0 + fw, y0, y0 + fh, 0, 1, 0, 3), np.ascontiguousarray(rgb))


def _text_width(text: str, size: int, font: str) -> int:
    from OpenImageIO import ImageBufAlgo as iba

    roi = iba.text_size(text, size, font)
    return max(roi.width, 0) if roi.defined else len(text) * size // 2


def _fit_text(text: str, width: int, size: int) -> str:
    """`text`, shortened with an ellipsis until it fits `width` pixels."""
    if _text_width(text, size, FONT) <= width:
        return text
    while len(text) > 1 and _text_width(text + "...", size, FONT) > width:
        text = text[:-1]
    return text + "..."
