"""Dailies in the studio's tools: a library's variants as an OpenTimelineIO timeline.

    write_otio("walker/", "walker-dailies.otio")      # impress review walker/ --otio walker-dailies.otio

One video track, one clip per variant in library order, each clip's media its review sequence (an
ImageSequenceReference to frame_NNNN.png at the sequence's rate, impress.render.sequences: the
library's renders, else rendered into the review folder), its source range the whole sequence, so a
clip plays at the motion's own time. Each clip's metadata["impress"] holds what a director or a
researcher looks for: the impression(s) and weights, the tempo (fundamental frequency, the
standard's, cycles, frames, fps, duration), the layer, and the review (latest status with who and
when, note count, rating summary per scale) from the review database when there is one; notes made
at a frame are markers at that frame. Media URLs are absolute file:// URLs (players resolve them
wherever the .otio is opened on the same storage).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from impress.atomic import write_text_atomic
from impress.batch.manifest import read_library
from impress.errors import InputError


def write_otio(library_dir: str | os.PathLike, out_path: str | os.PathLike, *,
               review_dir: str | os.PathLike | None = None, db: str | os.PathLike | None = None,
               size: tuple[int, int] = (256, 256), fps: float | None = None, camera: str | None = None,
               follow: bool | None = None) -> Path:
    """Write the library's dailies timeline to out_path (.otio, OTIO's JSON), atomically; returns its path."""
    import opentimelineio as otio

    from impress.analysis.reviewdb import open_existing
    from impress.render.sequences import review_sequences

    out_path = Path(out_path)
    if out_path.suffix.lower() != ".otio":
        raise InputError("the timeline's file name must end in .otio", out_path)
    lib = read_library(library_dir)
    review = Path(review_dir) if review_dir is not None else lib.dir / "review"
    sequences = review_sequences(lib, review, size=size, fps=fps, camera=camera, follow=follow)
    reviewed = _review_facts(open_existing(db, lib.dir), lib)

    rate = next(iter(sequences.values())).fps
    timeline = otio.schema.Timeline(name=f"{lib.name} impressions",
                                    global_start_time=otio.opentime.RationalTime(0, rate))
    timeline.metadata["impress"] = {"library": lib.name, "root": lib.root, "library_dir": str(lib.dir.resolve()),
                                    "variants": len(lib.variants)}
    track = otio.schema.Track(name="variants", kind=otio.schema.TrackKind.Video)
    timeline.tracks.append(track)
    for v in lib.variants:
        seq = sequences[v.name]
        span = otio.opentime.TimeRange(otio.opentime.RationalTime(0, seq.fps),
                                       otio.opentime.RationalTime(seq.frames, seq.fps))
        media = otio.schema.ImageSequenceReference(
            target_url_base=seq.dir.resolve().as_uri() + "/", name_prefix="frame_", name_suffix=".png",
            start_frame=0, frame_step=1, rate=seq.fps, frame_zero_padding=4, available_range=span,
            missing_frame_policy=otio.schema.ImageSequenceReference.MissingFramePolicy.error)
        clip = otio.schema.Clip(name=v.name, media_reference=media, source_range=span)
        facts = reviewed.get(v.name, {})
        clip.metadata["impress"] = {
            "variant": v.name, "kind": v.kind, "impressions": list(v.impressions), "weights": list(v.weights),
            "tempo": {"fundamental_hz": _num(v.info.get("fundamental_hz")),
                      "fundamental_hz_standard": _num(v.info.get("fundamental_hz_standard")),
                      "motion_frames": v.info.get("frames"), "motion_fps": _num(v.info.get("fps")), **seq.facts()},
            "layer": v.layer, "layer_sha256": v.info.get("sha256"),
            "review": {k: x for k, x in facts.items() if k != "markers"},
        }
        for note in facts.get("markers", []):
            at = otio.opentime.TimeRange(otio.opentime.RationalTime(min(note["frame"], seq.frames - 1), seq.fps),
                                         otio.opentime.RationalTime(0, seq.fps))
            marker = otio.schema.Marker(name=f"{note['author']}: {note['body'][:60]}", marked_range=at,
                                        color=otio.schema.MarkerColor.YELLOW)
            marker.metadata["impress"] = {"note": note["body"], "author": note["author"], "at": note["created_at"]}
            clip.markers.append(marker)
        track.append(clip)
    write_text_atomic(out_path, otio.adapters.write_to_string(timeline, "otio_json") + "\n")
    return out_path


def _review_facts(db: Any, lib: Any) -> dict[str, dict[str, Any]]:
    """{variant: {status, status_by, status_at, notes, ratings, markers}} from the review database
    (nothing when the library has none)."""
    if db is None:
        return {}
    try:
        shas = {v.name: str(v.info.get("sha256") or "") for v in lib.variants}
        statuses = db.latest_statuses(lib.name)
        notes = db.notes(lib.name)
        summary = db.rating_summary(lib.name, shas)
    finally:
        db.close()
    out: dict[str, dict[str, Any]] = {}
    for v in lib.variants:
        st = statuses.get(v.name)
        mine = [n for n in notes if n["variant"] == v.name]
        out[v.name] = {
            "status": st["status"] if st else "pending", "status_by": st["author"] if st else None,
            "status_at": st["created_at"] if st else None, "notes": len(mine),
            "ratings": {s: {k: x if k == "n" else _num(x) for k, x in d.items()}
                        for s, d in summary.get(v.name, {}).items()},
            "markers": [n for n in mine if n["frame"] is not None],
        }
    return out


def _num(x: Any) -> float | None:
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None
