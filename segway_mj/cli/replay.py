"""``segway-mj replay``: a logged run (MCAP) into Rerun, laid out as a live run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from segway_mj import scenario as scenario_mod
from segway_mj.cli.common import EXIT_BAD_INPUT, EXIT_OK, Subparsers
from segway_mj.cli.viewer import rerun_options, rerun_sink
from segway_mj.errors import LogError
from segway_mj.scenario import Scenario, ScenarioError

if TYPE_CHECKING:
    import numpy as np


def add_parser(sub: Subparsers) -> None:
    """The ``replay`` subcommand and its options."""
    replay = sub.add_parser(
        "replay", help="put a logged run (MCAP) into Rerun with the same layout as a live run"
    )
    replay.add_argument("log", type=Path, metavar="RUN.mcap")
    rerun_options(replay)


def handle(args: argparse.Namespace) -> int:
    """Send the log's rows to the viewer or the recording the flags name.

    Every column the run's sinks got is read back (``/segway/state`` and
    ``/segway/signals``), so the recording is the one ``run --rrd`` draws live. A replay
    that fails on the way leaves no recording under its final name.
    """
    from segway_mj.logs.mcap.read import read_run

    cols, meta = read_run(args.log)
    sc, params = _scenario(args.log, meta)
    _check_columns(args.log, sc, cols)
    run = meta.get("run", {"status": "unknown (recovered: the run record was lost)"})
    status, events = _run_record(args.log, run)
    viewer = _viewer(args, sc)
    wanted = viewer.rrd is not None
    n, step = len(cols["t"]), max(1, round((0.05 if args.realtime else 1.0) / sc.control_period))
    try:
        viewer.open(sc, {k: v for k, v in params.items() if k != "resolved"})
        for i in range(0, n, step):
            viewer.write({k: v[i : i + step] for k, v in cols.items()})
        viewer.close(status, events)
    except BaseException:
        viewer.abandon()  # half a recording is none: nothing gets the final name
        raise
    if wanted and viewer.rrd is None:
        return EXIT_BAD_INPUT  # the recording could not be written: the sink said why, once
    where = f" to {viewer.rrd}" if viewer.rrd is not None else ""
    print(f"replayed {n} steps of {sc.name} ({status}){where}")
    return EXIT_OK


def _scenario(log: Path, meta: dict[str, dict[str, str]]) -> tuple[Scenario, dict[str, str]]:
    """The logged run's scenario, rebuilt from its resolved parameters, and those parameters."""
    params = meta.get("parameters", {})
    if "resolved" not in params:
        raise LogError(f"{log}: no segway-mj parameters in the file's metadata")
    try:
        resolved = json.loads(params["resolved"])
    except ValueError as exc:
        raise LogError(f"{log}: the parameters' record is not JSON ({exc})") from None
    if not isinstance(resolved, dict):
        raise LogError(f"{log}: the parameters' record is not a segway-mj scenario record")
    sc = scenario_mod.from_resolved(
        resolved, source=str(log), text=meta.get("scenario", {}).get("text", "")
    )
    return sc, params


def _check_columns(log: Path, sc: Scenario, cols: dict[str, np.ndarray]) -> None:
    """A :class:`LogError` unless the log has every column a run of ``sc`` logs (what its
    recording draws): the state's and its pipeline's signals."""
    from segway_mj.native.workspace import pipeline_for
    from segway_mj.sim import STATE_FIELDS

    needed = (*STATE_FIELDS, *pipeline_for(sc).signals)
    missing = [name for name in needed if name not in cols]
    if missing:
        more = f" (and {len(missing) - 3} more)" if len(missing) > 3 else ""
        raise LogError(
            f"{log}: no {', '.join(missing[:3])}{more} in the log, which a run of {sc.name} "
            "logs (a log of another segway-mj version?)"
        )


def _run_record(log: Path, run: dict[str, str]) -> tuple[str, list[Any]]:
    """The logged run's status and events."""
    from segway_mj.sim import Event

    try:
        events = [Event(**e) for e in json.loads(run.get("events", "[]"))]
        return str(run["status"]), events
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{log}: the run record is not a segway-mj one ({exc!r})") from None


def _viewer(args: argparse.Namespace, sc: Scenario) -> Any:
    """The Rerun sink the flags ask for; a :class:`ScenarioError` if there is none."""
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
    return viewer
