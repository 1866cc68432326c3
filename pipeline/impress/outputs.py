"""Where a command may write: the one statement of impress's rules for output paths, which every
console command applies to its outputs before any work (one line naming the option and the path, exit
status 2, nothing written), and which holds while it runs (impress.atomic refuses a write onto a
protected input or a link at the last moment too).

* An output has one of the extensions its option documents (`-o FEATURES.csv` is a .csv).
* An output is never one of the command's inputs: the same file by device and inode, so another
  spelling, a symbolic link to it or a hard link counts; of a folder input, its files the command
  reads are inputs (a library's library.json, layers and renders: `files`), and a take folder (a
  capture's record: take.json, sensors.npz, journal/) is an input as a whole: nothing is written
  anywhere inside a take.
* A file output is not a symbolic link, and a folder output is a folder (or absent): impress neither
  writes through a link (that writes elsewhere) nor replaces one (that loses the user's link).
* Outputs written beside the named one (FEATURES.json beside FEATURES.csv) are declared (`Beside`),
  listed in the option's --help (`beside_help`), and replace only a file that is recognisably the
  tool's own output (a features table), never a user's file that happens to have that name.
* A command's outputs are distinct from each other.

    plan = OutputPlan(inputs=[*a.inputs], folders=[lib_dir])
    csv = plan.file(a.output, "-o", (".csv",), beside=[FEATURES_JSON])
    with plan.protected():   # the inputs stay refused as destinations while the stage runs
        run(...)
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from impress.errors import InputError

TAKE_MARKERS = ("take.json", "journal/body.bin")  # what makes a folder a take (impress.formats.take)


@dataclass(frozen=True)
class Beside:
    """An output a command writes beside the one named on its command line: the named path with
    `suffix` instead of its own; `what` for --help; `recognise(path)` says whether a file already
    there is the tool's own output (which may be replaced), else the command refuses to run."""

    suffix: str
    what: str
    recognise: Callable[[Path], bool]

    def path(self, named: str | os.PathLike) -> Path:
        return Path(named).with_suffix(self.suffix)


def beside_help(text: str, beside: Sequence[Beside], metavar: str) -> str:
    """An option's help, followed by the outputs written beside it."""
    extra = "; ".join(f"{Path(metavar).with_suffix(b.suffix).name} beside it ({b.what})" for b in beside)
    return f"{text}; also writes {extra}" if extra else text


def json_format_is(*formats: str) -> Callable[[Path], bool]:
    """A Beside.recognise for JSON outputs that declare `"format"` (the tool's own tables)."""

    def recognise(path: Path) -> bool:
        import json

        try:
            with open(path, "rb") as fh:
                head = fh.read(4096)
            start = json.loads(head) if len(head) < 4096 else None
        except (OSError, ValueError):
            start = None
        if isinstance(start, dict):
            return start.get("format") in formats
        # a long document: the format tag is the first key impress writes
        return any(head.lstrip().startswith(b'{"format": ' + json.dumps(f).encode()) for f in formats)

    return recognise


def is_take_folder(folder: str | os.PathLike) -> bool:
    """Whether `folder` is a take (what `impress capture` writes): it holds take.json or a journal."""
    return any((Path(folder) / m).is_file() for m in TAKE_MARKERS)


def enclosing_take(path: str | os.PathLike) -> Path | None:
    """The take folder `path` is in (or is), if any."""
    p = Path(os.path.realpath(path))
    for d in (p, *p.parents):
        if d.is_dir() and is_take_folder(d):
            return d
    return None


def _same_file(a: os.stat_result, b: os.stat_result) -> bool:
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


class OutputPlan:
    """A command's inputs and the outputs it declares, each checked as it is declared (see the module).

    inputs: files and folders the command reads (a take folder among them is protected entirely,
    another folder's files one by one when they are given in `files`).
    files: further files the command reads (a library's layers and renders)."""

    def __init__(self, inputs: Iterable[str | os.PathLike] = (), files: Iterable[str | os.PathLike] = ()) -> None:
        self.inputs: list[tuple[Path, os.stat_result]] = []
        self.takes: list[Path] = []
        files = list(files)
        # A folder input's files are its by name, present or not (a library's features.csv, made by its
        # next build): no output may take one of those names either.
        self.reserved = {os.path.realpath(p) for p in files}
        for p in [*inputs, *files]:
            p = Path(p)
            try:
                st = os.stat(p)
            except OSError:
                continue  # the stage says what is wrong with a missing input
            if stat.S_ISDIR(st.st_mode):
                if is_take_folder(p):
                    self.takes.append(Path(os.path.realpath(p)))
            else:
                self.inputs.append((p, st))
        self.outputs: list[tuple[Path, str]] = []
        self._written: list[tuple[Path, bool]] = []  # (resolved path, is a folder output)

    # ---- declaring outputs --------------------------------------------------------------------------
    def file(self, path: str | os.PathLike, option: str, suffixes: Sequence[str] | None = None,
             beside: Sequence[Beside] = ()) -> Path:
        """Check a file output (and the files written beside it); returns it as a Path."""
        path = Path(path)
        if suffixes and path.suffix.lower() not in suffixes:
            raise InputError(f"{option} must end in {' or '.join(suffixes)}, not {path.suffix or 'nothing'!r}", path)
        self._check(path, option, folder=False)
        for b in beside:
            other = b.path(path)
            self._check(other, f"{option} (beside it: {b.what})", folder=False)
            if other.exists() and not b.recognise(other):
                raise InputError(f"exists and is not {b.what} written by impress; {option} {path.name} writes "
                                 f"{other.name} beside it: move that file or name another {option}", other)
        return path

    def folder(self, path: str | os.PathLike, option: str) -> Path:
        """Check a folder output (created by the stage if absent)."""
        path = Path(path)
        self._check(path, option, folder=True)
        return path

    def _check(self, path: Path, option: str, *, folder: bool) -> None:
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise InputError(f"{option}: cannot use it ({exc.strerror})", path) from None
        if st is not None and stat.S_ISLNK(st.st_mode) and not folder:
            raise InputError(f"{option} is a symbolic link; impress does not write through or replace links "
                             "(remove it, or name another file)", path)
        if st is not None:
            st = os.stat(path) if stat.S_ISLNK(st.st_mode) else st
            if folder and not stat.S_ISDIR(st.st_mode):
                raise InputError(f"{option} exists and is not a folder", path)
            if not folder and stat.S_ISDIR(st.st_mode):
                raise InputError(f"{option} is a folder; name a file", path)
            for inp, ist in self.inputs:
                if _same_file(st, ist):
                    same = "" if os.path.realpath(inp) == os.path.realpath(path) else f" ({inp})"
                    raise InputError(f"{option} is one of this command's inputs{same}; impress never writes over "
                                     "an input", path)
        real = Path(os.path.realpath(path))
        if str(real) in self.reserved:
            raise InputError(f"{option} is one of the files of a folder this command reads; impress never writes "
                             "over an input", path)
        take = enclosing_take(real if folder and st is not None else real.parent)
        if take is not None or any(real == t or t in real.parents for t in self.takes):
            where = take or next(t for t in self.takes if real == t or t in real.parents)
            raise InputError(f"{option} is inside the take folder {where}; impress writes nothing into a take "
                             "(write it elsewhere)", path)
        for other, other_option in self.outputs:
            if other == real:
                raise InputError(f"{option} is also {other_option}: name two different files", path)
        self.outputs.append((real, option))
        self._written.append((real, folder))

    # ---- while the stage runs -----------------------------------------------------------------------
    @contextlib.contextmanager
    def protected(self) -> Iterator[None]:
        """Run the command's stage: first the temporaries an interrupted earlier run (SIGKILL) left in
        the output folders are swept (impress.atomic's name form only, of processes no longer alive),
        then the inputs are refused as destinations of any atomic write (and take folders as places)
        while the block runs."""
        from impress.atomic import protect, sweep_temporaries

        sweep_temporaries(dict.fromkeys(self.folders_written))
        with protect([p for p, _ in self.inputs], self.takes):
            yield

    @property
    def folders_written(self) -> list[Path]:
        """The folders the declared outputs are written into."""
        return [p if is_folder else p.parent for p, is_folder in self._written]
