"""The recorder: configure the devices, stream them into journals, and decode the journals into a take.

Every port has a reader thread that does nothing but read and append to the port's journal (one
unbuffered write per read, with the take clock's time), so the journal is the recording: a SIGKILL or
an unplugged device loses nothing already received. The decoded arrays are built from the journals
at the end (`decode_take`, the same code `impress capture --replay` runs) and written atomically with
take.json last. The main thread shows a progress line and ends the take at --duration, on Ctrl-C
(SIGINT), SIGTERM, or when the body port disconnects.
"""

from __future__ import annotations

import collections
import contextlib
import json
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import serial

from impress.atomic import write_text_atomic
from impress.capture import birdnet, cyberglove, flock
from impress.capture.frames import frames_from_slots
from impress.capture.journal import Journal, read_meta, read_stream
from impress.capture.ports import Clock, JournaledPort, open_port
from impress.capture.records import FORMATS, POSE_FORMATS
from impress.errors import InputError
from impress.formats.rig import default_rig
from impress.formats.take import Glove, Take, write_take

JOURNAL_DIR = "journal"
SESSION = "session.json"


@dataclass
class BodyOptions:
    """The body tracker: port URL, protocol ('flock' or 'birdnet'), sensors and their names, settings."""

    port: str
    protocol: str = "flock"
    sensors: int = 16
    baud: int = 115200
    format: str = "POSITION/MATRIX"
    hemisphere: str = "forward"
    report_every: int = 1
    pos_scale_in: float | None = None  # override (144 for an extended range transmitter)
    rate: float | None = None  # BIRDNET: measurement rate to set (Hz); None keeps the unit's
    poll_hz: float | None = None  # poll (Flock POINT / BIRDNET single shot) at this rate instead of streaming
    names: Sequence[str] | None = None
    settle_s: float = 0.6  # wait after FBB auto-configure
    rts_reset: bool = False  # Flock hardware reset over RTS before configuring
    timeout: float = 1.0


@dataclass
class GloveOptions:
    side: str
    port: str
    baud: int = 115200
    calibration: str | None = None  # JSON file; None: the default rig's [glove_calibration]


@dataclass
class _Reader:
    """One port's reader thread and what the main thread needs from it."""

    name: str
    port: JournaledPort
    chunks: collections.deque = field(default_factory=collections.deque)
    thread: threading.Thread | None = None
    error: str | None = None
    bytes: int = 0

    def run(self, stop: threading.Event) -> None:
        raw = self.port
        while not stop.is_set():
            try:
                data = raw.read_available(0.02)
            except (serial.SerialException, OSError) as exc:
                self.error = f"disconnect: {exc}"
                raw.journal.marker(raw.clock.now(), self.error)
                return
            if data:
                self.bytes += len(data)
                self.chunks.append(data)


def sensor_names(n: int, names: Sequence[str] | None) -> list[str]:
    """Names in address order: given, "default-rig" (the first n of the default rig TOML's sensors in
    its address order, impress.formats.rig), or sensor01, sensor02, ..."""
    if names is None:
        return [f"sensor{i + 1:02d}" for i in range(n)]
    names = [str(x) for x in names]
    if names == ["default-rig"]:
        rig = default_rig().address_order
        if n > len(rig):
            raise InputError(f"the default rig names {len(rig)} sensors, --sensors is {n}")
        return rig[:n]
    if len(names) != n or len(set(names)) != n:
        raise InputError(f"{len(names)} distinct sensor names given for {n} sensors")
    return names


def record_take(out_dir: str | Path, body: BodyOptions, gloves: Sequence[GloveOptions] = (),
                duration: float | None = None, *, progress: bool = True, stop: threading.Event | None = None,
                on_progress: Callable[[str], None] | None = None, progress_every: float | None = None) -> Take:
    """Record one take into `out_dir` (a new folder, or an empty one) and return it decoded.

    progress: show a progress line (on stderr, or through on_progress) every progress_every seconds
    (default 0.5 on a terminal, else 5). stop: set it to end the take from another thread."""
    out = Path(out_dir)
    jdir = out / JOURNAL_DIR
    if (out / "take.json").exists() or (jdir.exists() and any(jdir.iterdir())):
        raise InputError("already holds a take; record into a new folder", out)
    if body.protocol not in ("flock", "birdnet"):
        raise InputError(f"--protocol {body.protocol!r}: flock or birdnet")
    if body.format.upper() not in POSE_FORMATS:
        raise InputError(f"--format {body.format}: a take needs one of {', '.join(POSE_FORMATS)}")
    sides = [g.side for g in gloves]
    if len(set(sides)) != len(sides):
        raise InputError("two gloves on the same side")
    names = sensor_names(body.sensors, body.names)
    calibrations = {g.side: cyberglove.load_calibration(g.calibration) for g in gloves}
    stop = stop or threading.Event()
    clock = Clock()
    readers: list[_Reader] = []
    journals: list[Journal] = []
    drivers: list = []
    say = on_progress or _stderr_line
    old_handlers = None
    poller: threading.Thread | None = None
    if body.poll_hz is not None and not 0 < body.poll_hz <= 1000:
        raise InputError(f"--poll {body.poll_hz}: a rate in Hz above 0")
    made = [p for p in (out, jdir) if not p.exists()]  # the folders this take creates (not the user's)
    streamed = configured = False
    try:
        # ---- open and configure
        jb = Journal(jdir / "body.bin")
        journals.append(jb)
        port = JournaledPort(open_port(body.port, body.baud), jb, clock, body.port)
        readers.append(_Reader("body", port))
        if body.protocol == "flock":
            drv = flock.FlockDriver(port, body.sensors, body.format, body.hemisphere, body.report_every,
                                    body.pos_scale_in, body.settle_s, body.timeout, name=body.port)
            if body.rts_reset:
                drv.reset_rts()
            settings = drv.configure(body.baud).to_dict()
            warning = flock.baud_check(body.sensors, FORMATS[settings["format"]], settings["measurement_rate"],
                                       body.baud, body.report_every, settings["group"])
            if warning:
                say(f"impress capture: warning: {body.port}: {warning}")
        else:
            drv = birdnet.BirdnetDriver(port, body.sensors, body.format, rate=body.rate, timeout=body.timeout,
                                        name=body.port)
            settings = drv.configure().to_dict()
        drivers.append(drv)
        if body.poll_hz:
            settings = {**settings, "poll_hz": float(body.poll_hz), "fps": float(body.poll_hz)}
        jb.write_meta({**settings, "port": body.port, "names": names})
        for g in gloves:
            jg = Journal(jdir / f"glove_{g.side}.bin")
            journals.append(jg)
            gport = JournaledPort(open_port(g.port, g.baud), jg, clock, g.port)
            readers.append(_Reader(f"glove_{g.side}", gport))
            gdrv = cyberglove.CyberGloveDriver(gport, g.side, calibrations[g.side], timeout=body.timeout, name=g.port)
            gset = gdrv.configure(g.baud).to_dict()
            drivers.append(gdrv)
            jg.write_meta({**gset, "port": g.port})
        write_text_atomic(jdir / SESSION, json.dumps({
            "wall_start": clock.wall_start,
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(clock.wall_start)),
            "ports": [r.name for r in readers], "duration_requested": duration,
        }, indent=2) + "\n")

        configured = True
        # ---- stream (Ctrl-C and SIGTERM now end the take cleanly)
        old_handlers = _install_signals(stop)
        streamed = True  # from here on the journal is the take: kept, whatever happens
        for i, (r, drv) in enumerate(zip(readers, drivers, strict=True)):
            r.port.journal.marker(clock.now(), "stream")
            if i == 0 and body.poll_hz:
                poller = threading.Thread(target=_poll, args=(drv, body.poll_hz, stop), name="poller", daemon=True)
                poller.start()
            else:
                drv.start_stream()
        started = clock.now()
        for r in readers:
            r.thread = threading.Thread(target=r.run, args=(stop,), name=f"reader-{r.name}", daemon=True)
            r.thread.start()
        _monitor(readers, settings, stop, clock, started, duration, progress, say, progress_every)
    finally:
        stop.set()
        if poller is not None:
            poller.join(timeout=2)
        for i, (r, drv) in enumerate(zip(readers, drivers, strict=False)):
            with contextlib.suppress(Exception):
                r.port.journal.marker(clock.now(), "stop")
                if not (i == 0 and body.poll_hz):  # a POINT would only ask for one more record
                    drv.stop_stream()
        for r in readers:
            if r.thread is not None:
                r.thread.join(timeout=2)
        # read what is still in flight after the stop command (nothing is left unjournaled)
        for r in readers:
            if r.error is None:
                with contextlib.suppress(Exception):
                    end = time.monotonic() + 0.1
                    while time.monotonic() < end and r.port.read_available(0.03):
                        pass
            with contextlib.suppress(Exception):
                r.port.close()
        for j in journals:
            j.close()
        _restore_signals(old_handlers)
        if not streamed:  # nothing was recorded: leave no folder behind to block the name
            _discard_unstarted(journals, jdir, made, configured)
    take = decode_take(out)
    write_take(take, out)
    return take


def _discard_unstarted(journals: Sequence[Journal], jdir: Path, made: Sequence[Path], configured: bool) -> None:
    """Remove what a take that failed before streaming wrote: its journals (configuration bytes only)
    and their sidecars, the session file, and the folders it created when they are left empty. A
    user's file in the folder is never touched."""
    files = [j.path for j in journals] + [j.path.with_suffix(".json") for j in journals]
    if configured:
        files.append(jdir / SESSION)
    for f in files:
        with contextlib.suppress(FileNotFoundError):
            f.unlink()
    for d in sorted(made, key=lambda p: -len(p.parts)):  # the journal folder before the take's
        with contextlib.suppress(OSError):
            d.rmdir()  # only when empty


def _stderr_line(text: str) -> None:
    """A line on stderr; one starting with a carriage return overwrites the progress line in place."""
    print(text, file=sys.stderr, end="" if text.startswith("\r") else "\n", flush=True)


def _poll(drv, hz: float, stop: threading.Event) -> None:
    """Point mode: one request per period (Flock POINT, BIRDNET single shot); the reader thread
    journals the replies like a stream."""
    period = 1.0 / hz
    t = time.monotonic()
    while not stop.is_set():
        try:
            drv.request_one()
        except Exception:  # the port went away: the reader thread reports it
            return
        t += period
        stop.wait(max(0.0, t - time.monotonic()))


def _monitor(readers, settings, stop, clock, started, duration, progress, say, every=None) -> None:
    """Count records live (for the progress line) until the take should end."""
    body = readers[0]
    counters = [_live_counter(settings)] + [cyberglove.GloveDecoder() for _ in readers[1:]]
    last_print, last_counts, last_t = 0.0, [0] * len(readers), started
    interactive = sys.stderr.isatty()
    warned: set[str] = set()
    while not stop.is_set():
        time.sleep(0.05)
        now = clock.now()
        for r, c in zip(readers, counters, strict=True):
            while r.chunks:
                c.feed(r.chunks.popleft())
        if body.error is not None:
            say(f"\nimpress capture: {body.port.name}: body tracker {body.error}; ending the take")
            break
        if duration is not None and now - started >= duration:
            break
        for r, c in zip(readers, counters, strict=True):
            if r.name not in warned and now - started > 1.0 and r.bytes > 200 and c.records == 0:
                warned.add(r.name)
                say(f"impress capture: warning: {r.port.name}: {r.bytes} bytes but no valid record in "
                    f"{now - started:.1f} s: wrong record format, baud rate or device on this port?")
        if progress and now - last_print >= (every or (0.5 if interactive else 5.0)):
            counts = [c.records for c in counters]
            rates = [(n - m) / max(now - last_t, 1e-9) for n, m in zip(counts, last_counts, strict=True)]
            parts = [f"body {rates[0]:6.0f} rec/s, dropped {_dropped(counters[0])}"]
            for r, c, rate in zip(readers[1:], counters[1:], rates[1:], strict=True):
                parts.append(f"{r.name} {rate:4.0f} rec/s{', ' + r.error if r.error else ''}"
                             f"{f', bad {c.bad}' if c.bad else ''}")
            line = f"capture {now - started:7.1f} s | " + " | ".join(parts)
            say(("\r" + line) if interactive else line)
            last_print, last_counts, last_t = now, counts, now
    if progress and interactive:
        say("")


def _live_counter(settings: dict):
    if settings["protocol"] == "flock":
        return flock.FlockDecoder(FORMATS[settings["format"]], settings["sensors"], settings["group"])
    return birdnet.BirdnetDecoder(settings["sensors"])


def _dropped(counter) -> int:
    if isinstance(counter, flock.FlockDecoder):
        return max(0, counter._last_slot + 1 - counter.records) if counter.records else 0
    return counter.dropped


def _install_signals(stop: threading.Event):
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        stop.set()

    return {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}


def _restore_signals(old) -> None:
    for s, h in (old or {}).items():
        signal.signal(s, h)


# ---- decoding the journals ---------------------------------------------------------------------------
def decode_take(folder: str | Path) -> Take:
    """Rebuild the take's arrays from its journal folder (what --replay and the end of a take run)."""
    folder = Path(folder)
    jdir = folder / JOURNAL_DIR
    body_path = jdir / "body.bin"
    if not body_path.is_file():
        raise InputError("no journal/body.bin: not a take recorded by impress capture", folder)
    session = {}
    if (jdir / SESSION).is_file():
        with contextlib.suppress(json.JSONDecodeError, UnicodeDecodeError):
            session = json.loads((jdir / SESSION).read_text())
    meta = check_body_settings(read_meta(body_path), body_path.with_suffix(".json"))
    stream = read_stream(body_path)
    names = list(meta["names"])
    n = int(meta["sensors"])
    if meta["protocol"] == "flock":
        body = decode_flock(stream, meta)
    elif meta["protocol"] == "birdnet":
        body = birdnet.decode_journal_stream(stream, meta)
    else:
        raise InputError(f"unknown protocol {meta['protocol']!r}", body_path.with_suffix(".json"), "protocol")
    gloves, glove_info = {}, {}
    for side in ("left", "right"):
        path = jdir / f"glove_{side}.bin"
        if path.is_file():
            gmeta = read_meta(path)
            if not isinstance(gmeta, dict) or not isinstance(gmeta.get("calibration"), dict):
                raise InputError("not a glove's settings (no calibration)", path.with_suffix(".json"), "calibration")
            gs = read_stream(path)
            batch, dec = cyberglove.decode_stream(gs.data)
            cal = cyberglove.Calibration.from_dict(gmeta["calibration"], path.with_suffix(".json"))
            keep = batch.ok
            gloves[side] = Glove(gs.time_of(batch.end, spread=True)[keep], batch.raw[keep], cal.angles(batch.raw[keep]))
            glove_info[f"glove_{side}"] = {"records": int(keep.sum()), "error_records": int((~keep).sum()),
                                          "errors": batch.errors, "bad_pieces": dec.bad, "garbage_bytes": dec.garbage,
                                          "disconnect": _disconnect(gs.markers), **_damage(gs)}
            gloves_meta = {k: v for k, v in gmeta.items() if k != "calibration"}
            glove_info[f"glove_{side}"]["settings"] = gloves_meta
    if body["position"].shape[1] != n:
        raise InputError("decoded sensor count disagrees with the settings", body_path)
    info = {
        "devices": {"body": {k: v for k, v in meta.items() if k != "names"},
                    **{k: v["settings"] for k, v in glove_info.items()}},
        "dropped": {"body": body["dropped"],
                    **{k: v["error_records"] + v["bad_pieces"] for k, v in glove_info.items()}},
        "capture": {
            "body": {"records": body["records"], "garbage_bytes": body["garbage"], "bad_records": body["bad"],
                     "disconnect": _disconnect(stream.markers), **_damage(stream)},
            **{k: {kk: vv for kk, vv in v.items() if kk != "settings"} for k, v in glove_info.items()},
        },
        "started": session.get("started"),
        "replayed_from": JOURNAL_DIR,
    }
    return Take(fps=float(meta["fps"]), sensors=names, time=body["time"], position=body["position"],
                rotation=body["rotation"], valid=body["valid"], gloves=gloves, info=info)


def check_body_settings(meta: object, path: Path) -> dict:
    """The body journal's settings sidecar as decoding needs it (what the recorder wrote); InputError
    naming the file and key for anything else (an edited or damaged sidecar)."""
    import math

    from impress.motion import fps_problem

    if not isinstance(meta, dict):
        raise InputError("not a journal's settings (a JSON object)", path)

    def need(key: str, ok, what: str) -> None:
        v = meta.get(key)
        good = False
        with contextlib.suppress(TypeError, ValueError):
            good = key in meta and bool(ok(v))
        if not good:
            raise InputError(f"{key} must be {what}, not {v!r}", path, key)

    def number(v) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    need("protocol", lambda v: v in ("flock", "birdnet"), "flock or birdnet")
    need("sensors", lambda v: isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 126, "1 to 126")
    need("names", lambda v: isinstance(v, list) and len(v) == meta["sensors"] and all(isinstance(x, str) for x in v)
         and len(set(v)) == len(v), "a name for each sensor")
    need("fps", lambda v: number(v) and not fps_problem(v), "a frame rate")
    need("format", lambda v: isinstance(v, str) and v in FORMATS, f"one of {', '.join(FORMATS)}")
    need("pos_scale_in", lambda v: number(v) and v > 0, "a positive number of inches")
    if meta["protocol"] == "flock":
        need("group", lambda v: isinstance(v, bool), "true or false")
        need("hemisphere", lambda v: v in flock.HEMISPHERES, "a hemisphere")
        need("report_every", lambda v: v in (1, 2, 8, 32), "1, 2, 8 or 32")
        for key in ("measurement_rate", "crystal_mhz", "baud"):
            need(key, lambda v: number(v) and v > 0, "a positive number")
    return meta


def _damage(stream) -> dict:
    """The journal's unreadable byte ranges (skipped on replay), when it has any."""
    if not stream.damaged:
        return {}
    return {"journal_damaged_bytes": stream.damaged_bytes,
            "journal_damaged_at": [int(offset) for offset, _ in stream.damaged]}


def _disconnect(markers) -> str | None:
    for _, text in markers:
        if text.startswith("disconnect"):
            return text
    return None


def decode_flock(stream, meta: dict) -> dict:
    settings = flock.FlockSettings.from_dict(meta)
    fmt = FORMATS[settings.format]
    batch, garbage = flock.decode_stream(stream.data, fmt, settings.sensors, settings.group)
    dec = flock.decode_pose(batch, settings)
    out = frames_from_slots(batch.slot, settings.sensors, stream.time_of(batch.end), float(meta["fps"]), dec.ok,
                            dec.position, dec.rotation)
    out["garbage"] = int(garbage)
    return out


def replay_take(folder: str | Path) -> Take:
    """`impress capture --replay`: decode the journals again and rewrite the arrays and take.json."""
    take = decode_take(folder)
    write_take(take, folder)
    return take
