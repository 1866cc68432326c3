"""console: the `impress` command line, one small module per subcommand (after OpenTimelineIO's
console): each declares its options (`configure`) and a `main` that turns them into plain arguments of
one stage function, importing that stage only when it runs, so `impress --help` loads no numpy, USD or
Dask. impress.cli only dispatches.
"""

# In the order of the data flow, as `impress --help` lists them.
COMMANDS = ("capture", "calibrate", "ingest", "inspect", "character", "retarget", "blend", "library", "shot", "render",
            "review", "analyze", "demo")
