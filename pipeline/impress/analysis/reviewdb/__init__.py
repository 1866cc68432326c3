"""The review database: notes, approve/reject statuses and ratings on the paper's nine impression scales,
per variant of a library, in SQLite (LIBRARY_DIR/review.sqlite by default) or PostgreSQL (a studio's
shared server, `--db postgresql://...`), with one schema, versioned and migrated, and one code path.

    from impress.analysis.reviewdb import ReviewDB, SCALES
    with ReviewDB.open(None, library_dir="walker/") as db:
        db.set_ratings("walker", "sad_p100", sha, "observer-07", {"brightness": 2})
        db.rating_summary("walker")

Modules: scales (the nine seven-point scales and their words), schema (migrations), backend
(connections: SQLite / psycopg, the pool), store (ReviewDB and the checks of every write). The review
server (impress.render.server) writes through it; `impress analyze` reads the ratings back
(impress.analysis.ratings).
"""

from impress.analysis.reviewdb.backend import DEFAULT_FILE, Target, parse_target
from impress.analysis.reviewdb.scales import NEUTRAL, POINTS, SCALE_KEYS, SCALES, Scale
from impress.analysis.reviewdb.schema import LATEST, MIGRATIONS
from impress.analysis.reviewdb.store import (
    NAME_MAX,
    NOTE_MAX,
    STATUSES,
    ConflictError,
    ReviewDB,
    ReviewError,
    open_existing,
)

__all__ = [
    "DEFAULT_FILE", "LATEST", "MIGRATIONS", "NAME_MAX", "NEUTRAL", "NOTE_MAX", "POINTS", "SCALES", "SCALE_KEYS",
    "STATUSES", "ConflictError", "ReviewDB", "ReviewError", "Scale", "Target", "open_existing", "parse_target",
]
