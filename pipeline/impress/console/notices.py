"""Python warnings raised by a stage, printed as the console's one-line warnings."""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Iterator


@contextlib.contextmanager
def printed_warnings(command: str) -> Iterator[None]:
    """Run the block catching the impress warnings it raises (UserWarning subclasses of the stages) and
    print each once as `impress COMMAND: warning: MESSAGE` on stderr when the block ends, unless it ends
    in an error (then the error's one line is all the command says)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        yield
        seen = set()
        for w in caught:
            text = str(w.message).splitlines()[0] if str(w.message) else type(w.message).__name__
            if text not in seen:
                seen.add(text)
                print(f"impress {command}: warning: {text}", file=sys.stderr)
