"""The long fuzzing run: tests/test_fuzz.py's table (every row, the slow ones too: renders and review
pages), for as many minutes as given, round-robin over the rows, with fresh random examples each round.
Each failure is shrunk by hypothesis and reported as the row's name and the Mutation that shows it:
fix the cause, then add the Mutation to the row's `examples` so every `make test` replays it.

    .venv/bin/python tools/fuzz.py --minutes 10 [--rows ingest-bvh,replay-journal] [--per-round 25]
                                   [--findings build/fuzz-findings.txt]

Prints one line per round and row (examples run, seconds, failures) and the findings at the end; exit
status 1 when anything was found.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "pipeline"))
sys.path.insert(0, str(ROOT / "tests"))

import test_fuzz  # noqa: E402  (tests/test_fuzz.py: the table, the checks, the material)


def falsifying(exc: BaseException, failures: list) -> list[tuple[str, str]]:
    """(the Mutation, as written, and the first line of what failed) of each distinct failure hypothesis
    reports: one, or several in an ExceptionGroup, each with its shrunk example in its notes."""
    out = []
    for e in exc.exceptions if isinstance(exc, BaseExceptionGroup) else [exc]:
        notes = "\n".join(getattr(e, "__notes__", []))
        m = re.search(r"mutation=(.*?),\n\)", notes, re.S)
        mutation = m.group(1) if m else repr(failures[-1] if failures else None)
        lines = "".join(traceback.format_exception_only(type(e), e)).strip().splitlines()
        out.append((mutation, lines[0] if lines else type(e).__name__))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--rows", help="comma-separated row names (default: every row)")
    ap.add_argument("--per-round", type=int, default=25, help="examples per row and round (default 25)")
    ap.add_argument("--findings", type=Path, help="also write the findings to this file")
    a = ap.parse_args(argv)
    rows = test_fuzz.ROWS
    if a.rows:
        wanted = set(a.rows.split(","))
        unknown = wanted - {r.name for r in rows}
        if unknown:
            ap.error(f"no row named {', '.join(sorted(unknown))} (have: {', '.join(r.name for r in rows)})")
        rows = [r for r in rows if r.name in wanted]
    findings: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        material = test_fuzz.make_material(Path(tmp) / "material")
        print(f"material made in {time.monotonic() - t0:.1f} s", flush=True)
        end = time.monotonic() + 60 * a.minutes  # (the minutes are fuzzing's, not the material's)
        rnd = 0
        while time.monotonic() < end:
            rnd += 1
            for row in rows:
                if time.monotonic() >= end:
                    break
                t = time.monotonic()
                test = test_fuzz.row_test(row, material, a.per_round, derandomize=False, database=None)
                try:
                    test()
                    status = "ok"
                except BaseException as exc:  # a failure (or several): hypothesis has shrunk each
                    if isinstance(exc, KeyboardInterrupt):
                        raise
                    status = f"FOUND {type(exc).__name__}"
                    for mutation, detail in falsifying(exc, test.failures):
                        findings.append(f"{row.name}: {mutation}  # {detail[:200]}")
                        print(f"  finding: {findings[-1]}", flush=True)
                    if a.findings is not None:
                        a.findings.parent.mkdir(parents=True, exist_ok=True)
                        a.findings.write_text("".join(f + "\n" for f in findings))
                print(f"round {rnd} {row.name:26s} {a.per_round} examples {time.monotonic() - t:6.1f} s  {status}",
                      flush=True)
    print(f"\n{len(findings)} finding(s)" + (": add each Mutation to its row's examples" if findings else ""))
    for f in findings:
        print("  " + f)
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
