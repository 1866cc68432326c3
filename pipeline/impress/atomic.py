"""Atomic output and the files impress owns: write to a temporary file in the destination folder, rename
into place on success, so that no half-written file is ever left under its final name.

Every temporary impress makes (file or folder) has a name of its own form,
`.impress-tmp-<host>-<pid>-<token>.<destination name>`: a run killed midway (SIGKILL, power loss) leaves
only such names behind, which the next run into that folder recognises and sweeps
(`sweep_temporaries`), and nothing else is ever taken for a temporary (a user's `.git` or `.notes`
beside the outputs is theirs). The host and pid say whose it is: a temporary of a process still alive
on this host is left alone.

Where a write would replace something it must not, it is refused (InputError, one line naming the
destination): a symbolic link (replacing it would drop the user's link, writing through it would write
elsewhere) or a file registered as one of the running command's inputs (`protect`). Files impress owns
and writes in place (a lock, a journal) are created with O_EXCL | O_NOFOLLOW (`create_owned`), and the
folders it makes inside an output are made without following links (`make_folders`).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import secrets
import shutil
import socket
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path

from impress.errors import InputError

TEMP_PREFIX = ".impress-tmp-"
_HOST = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]
_TEMP_RE = re.compile(r"^\.impress-tmp-([0-9a-f]{8})-(\d+)-[0-9a-f]+\.")


def _process_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# Read once, at import (single-threaded): temporaries are made private (0600), but an output is for
# others to read, so the temporary gets the mode an ordinary open() would have given it before the rename.
_FILE_MODE = 0o666 & ~_process_umask()

# (st_dev, st_ino) of the running command's inputs, and folders nothing may be written into (take
# folders): see protect(). Empty unless a command registered them.
_PROTECTED: set[tuple[int, int]] = set()
_PROTECTED_DIRS: list[str] = []


# ---- temporaries --------------------------------------------------------------------------------------
def temp_name(dest_name: str) -> str:
    """The name of a new temporary for `dest_name`: owned form, this host and process, a random token;
    it ends with the destination's own name, so writers that go by the extension pick the same format."""
    return f"{TEMP_PREFIX}{_HOST}-{os.getpid()}-{secrets.token_hex(4)}.{dest_name}"


def temp_owner(name: str) -> tuple[str, int] | None:
    """(host hash, pid) of a temporary's name, or None when the name is not an impress temporary."""
    m = _TEMP_RE.match(name)
    return (m.group(1), int(m.group(2))) if m else None


def _alive_here(host: str, pid: int) -> bool:
    if host != _HOST:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    try:  # a zombie (killed, not yet reaped by its parent or init) writes nothing more
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[-1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def sweep_temporaries(folders: Iterable[str | os.PathLike], *, other_hosts: bool = False) -> list[Path]:
    """Remove the temporaries (files and folders of impress's own name form) that an interrupted run
    left directly in `folders`: those of a process that is no longer alive on this host, and, with
    `other_hosts` (a caller that holds the folder's lock, so no run elsewhere is writing it), those
    made on other hosts. Nothing of another name is touched. Returns what was removed."""
    removed = []
    for folder in folders:
        try:
            entries = list(os.scandir(folder))
        except (FileNotFoundError, NotADirectoryError):
            continue
        for e in entries:
            owner = temp_owner(e.name)
            if owner is None or _alive_here(*owner) or (owner[0] != _HOST and not other_hosts):
                continue
            p = Path(e.path)
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    p.unlink()
            removed.append(p)
    return removed


def make_temp_folder(parent: str | os.PathLike, dest_name: str) -> Path:
    """A new private folder of the temporary name form in `parent` (renamed into place by the caller)."""
    path = Path(parent) / temp_name(dest_name)
    os.mkdir(path, 0o700)
    return path


# ---- refusals -----------------------------------------------------------------------------------------
@contextlib.contextmanager
def protect(files: Iterable[str | os.PathLike] = (), folders: Iterable[str | os.PathLike] = ()) -> Iterator[None]:
    """While the block runs, refuse (InputError) any atomic write onto one of `files` (by device and
    inode: another spelling or a hard link is the same file) or anywhere inside `folders`."""
    ids = set()
    for f in files:
        with contextlib.suppress(OSError):
            st = os.stat(f)
            ids.add((st.st_dev, st.st_ino))
    dirs = [os.path.realpath(d) for d in folders]
    new_ids = ids - _PROTECTED
    _PROTECTED.update(new_ids)
    _PROTECTED_DIRS.extend(dirs)
    try:
        yield
    finally:
        _PROTECTED.difference_update(new_ids)
        for d in dirs:
            _PROTECTED_DIRS.remove(d)


def check_destination(dest: str | os.PathLike) -> None:
    """InputError unless `dest` may be replaced: not a symbolic link, not a folder, not a protected
    input, not inside a protected folder."""
    dest = Path(dest)
    try:
        st = os.lstat(dest)
    except FileNotFoundError:
        st = None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise InputError("is a symbolic link; impress does not write through or replace links (remove it, "
                             "or name another file)", dest)
        if stat.S_ISDIR(st.st_mode):
            raise InputError("is a folder, not a file", dest)
        if (st.st_dev, st.st_ino) in _PROTECTED:
            raise InputError("is one of this command's inputs; impress never writes over an input", dest)
    if _PROTECTED_DIRS:
        real = os.path.realpath(dest.parent)
        for d in _PROTECTED_DIRS:
            if real == d or real.startswith(d + os.sep):
                raise InputError(f"is inside {d}, an input take folder; impress writes nothing into a take", dest)


# ---- writing --------------------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_path(dest: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `dest` (same extension, so writers pick the same format); on a clean
    exit rename it onto `dest`, on an exception remove it. An OSError about the temporary is re-raised
    naming `dest` (the user's name for it); see check_destination for what is refused."""
    dest = Path(dest)
    check_destination(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.parent / (temp_name(dest.name) + (suffix or ""))
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600))
    try:
        yield tmp
        os.chmod(tmp, _FILE_MODE)
        check_destination(dest)  # (a link put there while the file was written)
        os.replace(tmp, dest)
    except OSError as exc:
        _remove(tmp)
        if exc.filename is not None and os.fspath(exc.filename) == os.fspath(tmp):
            raise type(exc)(exc.errno, exc.strerror, os.fspath(dest)) from None
        raise
    except BaseException:
        _remove(tmp)
        raise


def replace_into(src: str | os.PathLike, dest: str | os.PathLike) -> None:
    """Rename a finished file (or folder) of impress's onto `dest`, refused as check_destination says
    (a folder at `dest` is replaced only when `src` is a folder too, and is empty)."""
    if not os.path.isdir(src):
        check_destination(dest)
    os.replace(src, dest)


def _remove(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        path.unlink()


def write_bytes_atomic(dest: str | os.PathLike, data: bytes) -> None:
    with atomic_path(dest) as tmp, open(tmp, "wb") as fh:
        fh.write(data)


def write_text_atomic(dest: str | os.PathLike, text: str) -> None:
    write_bytes_atomic(dest, text.encode("utf-8"))


def create_owned(path: str | os.PathLike, mode: int = 0o644, *, flags: int = os.O_RDWR) -> int:
    """Open a file impress owns and writes in place (a lock, a journal), creating it if absent: never
    through a symbolic link (InputError naming it), and a new file with O_EXCL, so that a file put
    there by anyone else in between is opened as it is, not followed. Returns the descriptor."""
    path = Path(path)
    for _ in range(2):
        try:
            return os.open(path, flags | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, mode)
        except FileExistsError:
            pass
        try:
            return os.open(path, flags | os.O_NOFOLLOW)
        except FileNotFoundError:  # removed in between: create it again
            continue
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise InputError("is a symbolic link where impress keeps a file of its own; remove it", path) from None
            raise
    raise InputError("appears and disappears while impress opens it", path)


def make_folders(path: str | os.PathLike, root: str | os.PathLike) -> Path:
    """mkdir -p of `path` below `root` (itself made as given), refusing (InputError) a symbolic link or a
    file at any level below `root`: a folder impress makes inside an output stays inside it."""
    path, root = Path(path), Path(root)
    root.mkdir(parents=True, exist_ok=True)
    d = root
    for part in path.relative_to(root).parts:
        d = d / part
        try:
            os.mkdir(d)
            continue
        except FileExistsError:
            pass
        st = os.lstat(d)
        if stat.S_ISLNK(st.st_mode):
            raise InputError("is a symbolic link where impress makes a folder of its own; remove it", d)
        if not stat.S_ISDIR(st.st_mode):
            raise InputError("is a file where impress makes a folder of its own", d)
    return path
