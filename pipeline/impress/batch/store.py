"""The library's record of finished work: content-addressed, so a rerun (after a crash, a SIGKILL or an
edit of the spec) redoes exactly what is missing or changed and nothing else.

Every task has a key: the sha256 of everything its output depends on (input files' hashes, weights,
options, and the source code of the stages that compute it). When a task has written its outputs
(each atomically), it writes `LIBRARY_DIR/.impress/done/<key>.json` with the sha256 of every file it
wrote. A task is finished iff its record exists and every file it names still has that hash; a layer
that a crash left half-written can only be a temporary file, never one under its final name.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from collections.abc import Iterable, Iterator, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

from impress.atomic import create_owned, make_folders, write_text_atomic
from impress.atomic import sweep_temporaries as sweep_owned
from impress.errors import InputError

STATE_DIR = ".impress"
# Stages whose source decides the content of a library's files: a change to any invalidates records.
# Layers depend on the blend and USD code; renders and the review page on the render stage as well.
LAYER_CODE = ("motion.py", "rotations.py", "units.py", "atomic.py", "formats", "characters", "spectral", "usd",
              "batch/graph.py")
RENDER_CODE = LAYER_CODE + ("render",)
FEATURES_CODE = LAYER_CODE + ("analysis",)
REVIEW_CODE = RENDER_CODE + ("analysis",)  # the page plots the features against weight


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def task_key(code: tuple[str, ...] = LAYER_CODE, **facts: Any) -> str:
    """sha256 of the facts (JSON, sorted keys) and of the source of the `code` stages."""
    blob = json.dumps({"code": code_fingerprint(code), **facts}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


@lru_cache(maxsize=8)
def code_fingerprint(parts: tuple[str, ...] = LAYER_CODE) -> str:
    """sha256 over the source files of the given parts of the pipeline package."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for entry in parts:
        p = root / entry
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p] if p.exists() else []
        for f in files:
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


@lru_cache(maxsize=1)
def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def publish(path: str | os.PathLike) -> None:
    """Give an output the permissions of an ordinary file (0666 or, for a folder, 0777, less the
    umask): temporary files and folders are made private (0600 / 0700), and a library is for others
    to read."""
    p = Path(path)
    mode = (0o777 if p.is_dir() else 0o666) & ~_umask()
    if p.stat().st_mode & 0o777 != mode:
        os.chmod(p, mode)


class TaskStore:
    """Records of finished tasks under LIBRARY_DIR/.impress/done/."""

    def __init__(self, library_dir: str | os.PathLike) -> None:
        self.root = Path(library_dir)
        self.dir = self.root / STATE_DIR / "done"

    def record_path(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def record(self, key: str) -> dict[str, Any] | None:
        """The record as committed (its files not checked), None when there is none or it cannot be read."""
        try:
            return json.loads(self.record_path(key).read_text())
        except (OSError, ValueError):
            return None

    def lookup(self, key: str) -> dict[str, Any] | None:
        """The record of a finished task whose files are all intact, else None."""
        record = self.record(key)
        if record is None:
            return None
        for rel, digest in record.get("files", {}).items():
            f = self.root / rel
            if not f.is_file() or sha256_file(f) != digest:
                return None
        return record

    def forget(self, key: str) -> None:
        """Drop the record of a task about to run again (one that `lookup` found invalid): a record in
        the store is then always of a finished run of its task."""
        with contextlib.suppress(FileNotFoundError):
            self.record_path(key).unlink()

    def prune(self, keep: Iterable[str]) -> list[str]:
        """Delete the outputs of records not in `keep` (a spec that lost a variant, options that
        changed) unless a kept record names the same file, and those records. Only files this store
        recorded are ever deleted. Returns the deleted paths, relative to the library."""
        keep = set(keep)
        try:  # names only, no Path per record: the common case (nothing stale) reads nothing else
            names = [e.name[:-5] for e in os.scandir(self.dir) if e.name.endswith(".json") and e.name[0] != "."]
        except FileNotFoundError:
            names = []
        stale = [k for k in names if k not in keep]  # (a dot-name is a temporary)
        if not stale:
            return []
        kept_files: set[str] = set()
        for k in names:
            if k in keep:
                kept_files.update((self.record(k) or {}).get("files", {}))
        removed = []
        for k in stale:
            for rel in (self.record(k) or {}).get("files", {}):
                if ".." in Path(rel).parts or Path(rel).is_absolute():  # not a record this store wrote
                    continue
                if rel not in kept_files and (self.root / rel).is_file() and not (self.root / rel).is_symlink():
                    (self.root / rel).unlink()
                    removed.append(rel)
            self.forget(k)
        for rel in removed:  # folders left empty (a clip bundle, a turntable's frames)
            d = (self.root / rel).parent
            while d != self.root and d.is_dir() and not any(d.iterdir()):
                d.rmdir()
                d = d.parent
        return sorted(removed)

    def owned_files(self) -> set[str]:
        """Every file (relative to the library, posix) that a committed record names: what the builds
        made, and the only files a build may replace or prune."""
        owned: set[str] = set()
        try:
            names = [e.name[:-5] for e in os.scandir(self.dir) if e.name.endswith(".json") and e.name[0] != "."]
        except FileNotFoundError:
            return owned
        for k in names:
            owned.update((self.record(k) or {}).get("files", {}))
        return owned

    def commit(self, key: str, record: Mapping[str, Any], files: Iterable[str | os.PathLike]) -> dict[str, Any]:
        """Hash `files` (absolute, or relative to the library) into the record and write it atomically."""
        out = dict(record)
        hashes = {}
        for f in files:
            f = Path(f)
            rel = f.relative_to(self.root) if f.is_absolute() else f
            publish(self.root / rel)
            for d in (self.root / rel).parents:  # folders up to the library (a clip bundle)
                if d == self.root or self.root not in d.parents:
                    break
                publish(d)
            hashes[rel.as_posix()] = sha256_file(self.root / rel)
        out["files"] = hashes
        out["key"] = key
        write_text_atomic(self.record_path(key), json.dumps(out, indent=1, sort_keys=True) + "\n")
        return out


@contextlib.contextmanager
def library_lock(library_dir: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on LIBRARY_DIR for one build (released by the OS if the process dies);
    InputError when another build holds it. The lock file is the library's own: never opened through
    a symbolic link (a link there is refused), created exclusively when absent."""
    state = make_folders(Path(library_dir) / STATE_DIR, library_dir)
    fd = create_owned(state / "lock", 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise InputError(f"another impress library run (pid {other}) is writing this folder",
                             library_dir) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


# The folders a build writes into (temporaries appear only there); the state folder's records last.
OUTPUT_FOLDERS = ("", "variants", "renders", "licenses", "review", "review/turntables", "review/stills",
                  "review/strips", "review/plots")


def sweep_temporaries(library_dir: str | os.PathLike, folders: Iterable[str] = OUTPUT_FOLDERS) -> int:
    """Remove the temporaries an interrupted run left in the library's output folders and its records'
    folder: files and folders of impress.atomic's temporary name form only (a user's `.git` or other
    dot-names there are not the build's and stay). Call with the library lock held (so temporaries
    made on other hosts, by a cluster's workers, are stale too). Returns how many."""
    root = Path(library_dir)
    dirs = [root / sub for sub in folders] + [root / STATE_DIR / "done"]
    return len(sweep_owned(dirs, other_hosts=True))
