"""`impress review`: a library's review: the static HTML page (contact sheet, previews, plots, table), the
review server (variants in step, notes, statuses, ratings), or an OpenTimelineIO timeline of dailies."""

from __future__ import annotations

import argparse

from impress.console.options import add_camera, positive_float, positive_int

HELP = "review a library: static HTML page, --serve a review server, --otio a dailies timeline"


def _port(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not a port number") from None
    if not 0 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"{value!r}: a port is 0 (any free one) to 65535")
    return n


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("library", help="LIBRARY_DIR (holds library.json)")
    p.add_argument("-o", "--output", metavar="REVIEW_DIR", help="REVIEW_DIR (default LIBRARY_DIR/review): index.html, "
                   "sheet.png, turntables/, stills/, strips/, plots/; nothing else in it is touched")
    p.add_argument("--size", default="256x256", metavar="WxH", help="size of frames rendered here (256x256)")
    p.add_argument("--steps", type=positive_int,
                   help="the page's previews as turntables of N camera steps over the whole variant, "
                   "whatever its tempo (default: frames at the motion's own time)")
    p.add_argument("--fps", type=positive_float, metavar="FPS",
                   help="review frame rate of frames rendered here (default: the library's renders, else "
                   "the motion's own)")
    add_camera(p, default=None)
    p.add_argument("--joints", help="comma-separated joints to plot (default: the four that move most)")
    p.add_argument("--strips", action="store_true", help="contact sheet cells of four key poses, not one still")
    p.add_argument("--serve", action="store_true",
                   help="serve the review on localhost: variants in step, notes, statuses, ratings (Ctrl-C stops)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (127.0.0.1: this machine only; 0.0.0.0 lets the studio in)")
    p.add_argument("--port", type=_port, default=8765, help="port to listen on (8765; 0: any free one)")
    p.add_argument("--blind", action="store_true",
                   help="with --serve, a rating study: variants as codes in a drawn order, no names, weights or "
                   "other raters' ratings and notes shown")
    p.add_argument("--db", metavar="PATH|URL",
                   help="review database: a SQLite file (default LIBRARY_DIR/review.sqlite) or "
                   "postgresql://USER@HOST/DB for a studio's shared one")
    p.add_argument("--otio", metavar="OUT.otio",
                   help="write an OpenTimelineIO timeline: one clip per variant, its frames as media")


def main(a: argparse.Namespace) -> int:
    from impress.render.turntable import parse_size

    size = parse_size(a.size)
    if a.blind and not a.serve:
        from impress.errors import InputError

        raise InputError("--blind is an option of the review server: give --serve too", "--blind")
    camera, follow = a.camera, a.follow
    from impress.batch.manifest import read_library
    from impress.outputs import OutputPlan
    from impress.render.review import write_review

    lib = read_library(a.library)  # (a library.json naming ../x is refused here, before anything)
    plan = OutputPlan(inputs=[a.library], files=lib.files())
    if not a.serve or a.otio:  # (the server writes its renders as they are asked for, each checked then)
        plan.folder(a.output if a.output is not None else lib.dir / "review", "-o")
    if a.otio:
        plan.file(a.otio, "--otio", (".otio",))
    if not a.serve and not a.otio:
        joints = [j.strip() for j in a.joints.split(",") if j.strip()] if a.joints else None
        with plan.protected():
            page = write_review(a.library, a.output, size=size, steps=a.steps, joints=joints, strips=a.strips,
                                fps=a.fps, camera=camera, follow=follow)
        print(page)
        return 0
    if a.otio:
        from impress.render.dailies import write_otio

        with plan.protected():
            text = write_otio(a.library, a.otio, review_dir=a.output, db=a.db, size=size, fps=a.fps, camera=camera,
                              follow=follow)
        print(text)
    if a.serve:
        from impress.render.server import serve

        def ready(server) -> None:
            blind = ", blind: variants as codes" if server.blind else ""
            print(f"impress review: serving {server.lib.name} at {server.url} (database "
                  f"{server.db.target.display}{blind}); Ctrl-C stops", flush=True)

        with plan.protected():
            serve(a.library, ready=ready, review_dir=a.output, db=a.db, host=a.host, port=a.port, size=size,
                  fps=a.fps, camera=camera, follow=follow, blind=a.blind)
    return 0
