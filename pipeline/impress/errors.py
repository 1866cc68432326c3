"""The project's error types: a user's mistake is an InputError, shown as one line with exit status 2."""

from __future__ import annotations


class InputError(Exception):
    """Bad input from a user: a file that cannot be read, a spec that does not hold, a wrong option.

    The message names the file and the place (line, byte offset, key) and fits on one line; the CLI
    prints it and exits with status 2.
    """

    def __init__(self, message: str, path: object | None = None, where: str | None = None) -> None:
        self.path = None if path is None else str(path)
        self.where = where
        self.detail = message
        prefix = ""
        if self.path is not None:
            prefix = f"{self.path}:{where}: " if where else f"{self.path}: "
        super().__init__(prefix + message)


def read_json(path: object) -> object:
    """The parsed JSON of a file a user gave, or an InputError naming it (missing, unreadable, invalid)."""
    import json
    from pathlib import Path

    path = Path(str(path))
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", path, f"line {exc.lineno}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", path) from None


def read_format_json(path: object, fmt: str, missing: str, missing_at: object | None = None) -> dict:
    """A JSON document that declares `"format": fmt` (take.json, library.json): InputError `missing`
    naming `missing_at` (default the file) when it is not there, naming the file and key when it does
    not hold."""
    from pathlib import Path

    path = Path(str(path))
    if not path.is_file():
        raise InputError(missing, path if missing_at is None else missing_at)
    doc = read_json(path)
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        got = doc.get("format") if isinstance(doc, dict) else doc
        raise InputError(f"format must be {fmt!r}, got {got!r}", path, "format")
    return doc


def read_toml(path: object) -> dict:
    """The parsed TOML of a file a user gave, or an InputError naming it (missing, unreadable, invalid)."""
    import tomllib
    from pathlib import Path

    path = Path(str(path))
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"invalid TOML: {exc}", path) from None
