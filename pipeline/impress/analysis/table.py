"""The features table on disk: CSV for spreadsheets and plotting tools, JSON for programs (with the
meaning and unit of every column). Both are written atomically; a feature that does not apply (NaN, or
a joint the row's skeleton lacks) is an empty CSV cell and a JSON null, never a zero.

    input,variant,kind,impressions,weights,...,weight:sad,fundamental_hz,...,rom_deg:LowerArm_L,...
    lib/walker.usda,sad_p050,impression,sad,0.5,...,0.5,0.7712,...,41.3,...

JSON: {"format": "impress-features/1", "columns": [{"name", "description"}...], "rows": [{...}...]}
(impressions and weights as lists there, ';'-separated in the CSV).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from impress.analysis.features import describe
from impress.analysis.sources import ROW_META
from impress.atomic import write_text_atomic
from impress.errors import InputError

FORMAT = "impress-features/1"
_META_DOC = {
    "input": "the file the row was read from",
    "variant": "variant name in the asset root ('original:<impression>' for a library's input capture)",
    "kind": "standard | impression | mix | original | motion",
    "impressions": "impression names the motion carries (';'-separated in CSV)",
    "weights": "weight of each impression, parallel to impressions",
    "frames": "number of frames",
    "fps": "frames per second",
    "duration_s": "duration, s",
    "fundamental_hz_recorded": "fundamental frequency the blend recorded (ImpressionAPI), Hz",
}


def table_columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Column order: identity columns, weight:<impression> columns, then features in the order they
    first appear (so rows from different skeletons share one header)."""
    seen: dict[str, None] = {}
    weights: dict[str, None] = {}
    for row in rows:
        for k in row:
            if k in ROW_META:
                continue
            (weights if k.startswith("weight:") else seen).setdefault(k, None)
    return [k for k in ROW_META if any(k in r for r in rows)] + list(weights) + list(seen)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "" if not math.isfinite(value) else format(value, ".10g")
    if isinstance(value, list | tuple):
        return ";".join(_cell(v) for v in value)
    return str(value)


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return _jsonable(value.item())
    return value


def format_csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> str:
    """The table as CSV text (empty cells for NaN and for columns a row does not have)."""
    cols = list(columns or table_columns(rows))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in cols])
    return buf.getvalue()


def format_json(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str] | None = None,
    docs: Mapping[str, str] | None = None,
    fmt: str = FORMAT,
) -> str:
    """The table as JSON text: format tag, described columns (`docs` adds or overrides descriptions),
    rows with null for missing values."""
    cols = list(columns or table_columns(rows))
    docs = docs or {}
    columns_doc = [
        {"name": c, "description": docs.get(c) or _META_DOC.get(c) or _weight_doc(c) or describe(c)} for c in cols
    ]
    body = [json.dumps({c: _jsonable(row.get(c)) for c in cols}, allow_nan=False) for row in rows]
    # one line per column and per row: readable, diffable, and small for wide tables
    return (
        f'{{"format": {json.dumps(fmt)},\n "columns": [\n  '
        + ",\n  ".join(json.dumps(c) for c in columns_doc)
        + '\n ],\n "rows": [\n  '
        + ",\n  ".join(body)
        + "\n ]\n}\n"
    )


def _weight_doc(col: str) -> str:
    return f"weight of impression {col.split(':', 1)[1]!r}" if col.startswith("weight:") else ""


def write_table(
    rows: Sequence[Mapping[str, Any]],
    csv_path: str | os.PathLike,
    json_path: str | os.PathLike | None | bool = True,
    docs: Mapping[str, str] | None = None,
    fmt: str = FORMAT,
    empty_columns: Sequence[str] = (),
) -> tuple[Path, Path | None]:
    """Write rows as CSV at csv_path and as JSON beside it (csv_path with .json; another path, or
    False for none; `docs`: column descriptions for the JSON beyond the features' own; `fmt`: its format
    tag; `empty_columns`: the header of a table with no rows). Each file
    appears whole or not at all. Returns (csv path, json path or None)."""
    csv_path = Path(csv_path)
    cols = table_columns(rows) if rows else list(empty_columns)
    jp: Path | None
    if json_path is True:
        jp = csv_path.with_suffix(".json")
    elif json_path in (None, False):
        jp = None
    else:
        jp = Path(json_path)  # type: ignore[arg-type]
    csv_text, json_text = format_csv(rows, cols), format_json(rows, cols, docs, fmt) if jp else None
    write_text_atomic(csv_path, csv_text)
    if jp is not None and json_text is not None:
        write_text_atomic(jp, json_text)
    return csv_path, jp


def read_table(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows back from a features JSON (exact) or CSV (numbers parsed; empty cells as NaN; impressions and
    weights as lists)."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON ({exc.msg})", path, str(exc.lineno)) from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise InputError(f"not a features table (format is not {FORMAT})", path)
        return [{k: (math.nan if v is None else v) for k, v in r.items()} for r in doc.get("rows", [])]
    return list(_parse_csv(text, path))


def _parse_csv(text: str, path: Path) -> Iterable[dict[str, Any]]:
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if not header or "input" not in header:
        raise InputError("not a features table (no 'input' column)", path, "1")
    for line, cells in enumerate(reader, start=2):
        if len(cells) != len(header):
            raise InputError(f"{len(cells)} cells for {len(header)} columns", path, str(line))
        row: dict[str, Any] = {}
        for col, cell in zip(header, cells, strict=True):
            if col == "impressions":
                row[col] = [c for c in cell.split(";") if c]
            elif col == "weights":
                row[col] = [float(c) for c in cell.split(";") if c]
            elif col in ("input", "variant", "kind"):
                row[col] = cell
            else:
                row[col] = _number(cell)
        yield row


def _number(cell: str) -> Any:
    if cell == "":
        return math.nan
    try:
        return int(cell) if cell.lstrip("-").isdigit() else float(cell)
    except ValueError:
        return cell
