"""The `impress` command: dispatch only. Each subcommand is a module of impress.console (its options and
its `main`); a user's mistake (InputError, or OSError on a named file, or a bad option) and a lack of
resources (a full disk, not enough memory) are one line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from impress import __version__
from impress.console import COMMANDS

DESCRIPTION = ("USD production pipeline for motion capture: capture magnetic trackers and gloves, solve skeletons, "
               "synthesise impression variants in the frequency domain, review them.")


class Parser(argparse.ArgumentParser):
    """argparse with its errors on one line: `impress blend: error: ... (impress blend --help)`."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="impress", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"impress {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        mod = importlib.import_module(f"impress.console.{name}")
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.configure(p)
        p.set_defaults(main=mod.main)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from impress.errors import InputError

    try:
        return int(args.main(args) or 0)
    except BrokenPipeError:  # `impress inspect X | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 0
    except InputError as exc:
        print(f"impress {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a named file that cannot be read or written, a full disk, a quota
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"impress {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"impress {args.command}: error: not enough memory for this (a smaller input, or fewer --frames)",
              file=sys.stderr)
        return 2
    except Exception as exc:
        tf = sys.modules.get("pxr.Tf")  # (loaded only where USD was: then a damaged file USD reads lazily)
        if tf is None or not isinstance(exc, tf.ErrorException):
            raise
        from impress.usd.skel import usd_error_text

        print(f"impress {args.command}: error: a USD file could not be read ({usd_error_text(exc)})", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"impress {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
