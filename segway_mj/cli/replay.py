"""``segway-mj replay``: a logged run (MCAP) into Rerun, laid out as a live run."""

from __future__ import annotations

import argparse
from pathlib import Path

from segway_mj import scenario as scenario_mod
from segway_mj.cli.common import EXIT_OK, Subparsers
from segway_mj.cli.viewer import rerun_options, rerun_sink
from segway_mj.errors import LogError
from segway_mj.scenario import ScenarioError


def add_parser(sub: Subparsers) -> None:
    """The ``replay`` subcommand and its options."""
    replay = sub.add_parser(
        "replay", help="put a logged run (MCAP) into Rerun with the same layout as a live run"
    )
    replay.add_argument("log", type=Path, metavar="RUN.mcap")
    rerun_options(replay)


def handle(args: argparse.Namespace) -> int:
    """Send the log's rows to the viewer or the recording the flags name."""
    import json

    from segway_mj.logs.mcap.read import read_log
    from segway_mj.sim import Event

    cols, meta = read_log(args.log)
    params = meta.get("parameters", {})
    if "resolved" not in params:
        raise LogError(f"{args.log}: no segway-mj parameters in the file's metadata")
    sc = scenario_mod.from_resolved(
        json.loads(params["resolved"]),
        source=str(args.log),
        text=meta.get("scenario", {}).get("text", ""),
    )
    run = meta.get("run", {"status": "unknown (recovered: the run record was lost)"})
    events = [Event(**e) for e in json.loads(run.get("events", "[]"))]
    if args.rerun is None and args.rrd is None:
        raise ScenarioError(
            "replay",
            "--rerun/--rrd",
            "say where to: --rerun spawn, --rerun connect[=URL] or --rrd OUT.rrd",
        )
    if args.rrd is None and args.rerun[0] == "connect":
        from segway_mj.logs.rerun.viewer import reachable

        if not reachable(args.rerun[1]):  # nothing to replay into: bad input, not a warning
            raise ScenarioError(
                "replay", "--rerun", f"no viewer to replay into at {args.rerun[1]} and no --rrd"
            )
    viewer = rerun_sink(args, sc, args.log.with_suffix(".rrd"))
    if viewer is None:  # the viewer went away since the check
        raise ScenarioError("replay", "--rerun", "no viewer to replay into and no --rrd")
    viewer.open(sc, {k: v for k, v in params.items() if k != "resolved"})
    n, step = len(cols["t"]), max(1, round((0.05 if args.realtime else 1.0) / sc.control_period))
    try:
        for i in range(0, n, step):
            viewer.write({k: v[i : i + step] for k, v in cols.items()})
    finally:
        viewer.close(run["status"], events)
    where = f" to {viewer.rrd}" if viewer.rrd is not None else ""
    print(f"replayed {n} steps of {sc.name} ({run['status']}){where}")
    return EXIT_OK
