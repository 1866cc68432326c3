"""Serve an emulated glove driven by a motion; prints the address (pty slave path or socket://) to give
`impress capture`. Run `.venv/bin/python tools/emulate_glove.py --help`."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from impress.capture.emulators.run import main  # noqa: E402
from impress.usd.load import load_motion  # noqa: E402  (BVH or USD)

if __name__ == "__main__":
    sys.exit(main("glove", load_motion=load_motion))
