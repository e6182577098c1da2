"""``segway-mj sweep``: a base scenario over a grid or samples of keys, results to Parquet."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from segway_mj.cli.common import (
    EXIT_OK,
    Subparsers,
    check_writable,
    kept_after_stop,
    need_matplotlib,
    overrides,
    set_file_option,
    warn,
)
from segway_mj.scenario import ScenarioError


def add_parser(sub: Subparsers) -> None:
    """The ``sweep`` subcommand and its options."""
    sweep = sub.add_parser(
        "sweep", help="run a base scenario over a grid or samples of keys; results to Parquet"
    )
    sweep.add_argument(
        "spec", metavar="SPEC.toml|NAME", help="a sweep file, or a name from scenarios/sweeps/"
    )
    sweep.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="RESULTS.parquet",
        help="results file (default: ./runs/NAME.parquet); an existing one is resumed",
    )
    sweep.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help="processes (default 0: one per core; 1: sequential, in this process)",
    )
    sweep.add_argument(
        "--cluster",
        metavar="tcp://HOST:PORT",
        help="send chunks of runs to a Dask distributed scheduler",
    )
    sweep.add_argument(
        "--plot",
        metavar="MAP.png",
        help="draw outcome and settle-time maps over two swept keys (the suffix names the "
        "format: png, pdf, svg...; a folder gets NAME.png)",
    )
    set_file_option(sweep)
    sweep.add_argument("--x", dest="plot_x", metavar="KEY", help="the map's x axis")
    sweep.add_argument("--y", dest="plot_y", metavar="KEY", help="the map's y axis")


def handle(args: argparse.Namespace) -> int:
    """Run the sweep (resuming its results file), print its summary, draw the map."""
    from segway_mj.studies import results as store
    from segway_mj.studies import sweep as sweep_mod

    if args.cluster is not None:
        sweep_mod.check_cluster_address(args.cluster)
    spec = sweep_mod.load(args.spec)
    if args.set_files:
        spec = dataclasses.replace(spec, fixed=(*overrides(args), *spec.fixed))
    if args.workers < 0:
        raise ScenarioError("--workers", str(args.workers), "must be >= 0")
    axes = _plot_axes(args, spec)
    plot_path = None
    if args.plot is not None:
        need_matplotlib("--plot", args.plot)
        plot_path = sweep_mod.plot_path(args.plot, spec.name)
    output = args.output or Path("runs") / f"{spec.name}.parquet"
    check_writable(output, "-o")
    with store.locked(output):  # one sweep or league at a time on a results file
        return _sweep(args, spec, output, axes, plot_path)


def _sweep(
    args: argparse.Namespace,
    spec: Any,
    output: Path,
    axes: tuple[str, str] | None,
    plot_path: Path | None,
) -> int:
    """Run the checked sweep on ``output`` (held), print its summary, draw the map."""
    from segway_mj.studies import sweep as sweep_mod
    from segway_mj.studies.results import iter_rows

    # The runs on this machine start while the rest are validated; nothing is written
    # before every run is valid, and a bad one stops them (exit 2).
    runner: sweep_mod.Runner | None = None
    if not args.cluster:
        runner = sweep_mod.local_runner(args.workers)
    client = None
    try:
        early = None if runner is None else sweep_mod.head_start(runner, spec, output, args.workers)
        ids, made = sweep_mod.validated(spec, head_start=early)
        if plot_path is not None and len(set(axes or spec.plot or spec.axes[:2])) < 2:
            raise ScenarioError(spec.source, "plot", "--plot needs two swept keys")
        if plot_path is not None:
            check_writable(plot_path, "--plot")
        _, note = sweep_mod.resume_state(spec, output, ids)  # refuses a file it would cut down
        if note is not None:
            warn(note)
        if runner is None:
            runner, client = sweep_mod.cluster_runner(args.cluster)
        parallel = 2 * len(client.nthreads()) if client is not None else args.workers
        result = sweep_mod.run_sweep(
            spec, output, runner, workers=parallel, ids=ids, made=made, rows=False
        )
    finally:
        if runner is not None:
            sweep_mod.close_runner(runner)
        if client is not None:
            client.close()
    del made
    # The summary and the map read the results file a batch at a time: no sweep is held whole.
    print(sweep_mod.summary_text(spec, iter_rows(output)))
    print(
        f"results           {output} ({result['done']} of {result['runs']} runs"
        + (f", {result['skipped']} already there" if result["skipped"] else "")
        + ")"
    )
    if plot_path is not None and result["done"]:
        sweep_mod.plot(spec, iter_rows(output), plot_path, axes)
        print(f"map               {plot_path}")
    if result["interrupted"]:
        return kept_after_stop()
    return EXIT_OK


def _plot_axes(args: argparse.Namespace, spec: Any) -> tuple[str, str] | None:
    """The map's axes ``--x`` and ``--y`` name (both swept keys), or None if neither."""
    if not (args.plot_x or args.plot_y):
        return None
    if not (args.plot_x and args.plot_y):
        raise ScenarioError("--x/--y", "plot axes", "give both --x and --y")
    for k in (args.plot_x, args.plot_y):
        if k not in spec.axes:
            raise ScenarioError("--x/--y", k, f"not a swept key ({', '.join(spec.axes)})")
    return (args.plot_x, args.plot_y)
