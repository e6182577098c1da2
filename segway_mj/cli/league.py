"""``segway-mj league``: controllers scored on one suite of scenarios (Markdown, PNG, Parquet),
with the optional region-of-attraction and margin tables."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from segway_mj.cli.common import (
    EXIT_OK,
    Subparsers,
    check_writable,
    cluster,
    kept_after_stop,
    need_matplotlib,
)
from segway_mj.controllers.catalog import LAWS
from segway_mj.outputs import atomic_output
from segway_mj.scenario import ScenarioError


def add_parser(sub: Subparsers) -> None:
    """The ``league`` subcommand and its options."""
    league = sub.add_parser(
        "league",
        help="score controllers on one suite of scenarios: Markdown table, PNG, Parquet",
    )
    league.add_argument("--suite", default="paper", metavar="NAME|FILE.toml", help="default: paper")
    league.add_argument(
        "--controllers",
        default=",".join(LAWS),
        metavar="A,B,...",
        help="built-in laws, MODULE:CLASS or OVERLAY.toml (tuned gains, or a class with its "
        "[controller.custom] arguments), each optionally LABEL=...; default: every built-in law",
    )
    league.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="RESULTS.parquet",
        help="results file (default: ./runs/league-SUITE.parquet); an existing one is resumed "
        "and keeps the rows of earlier leagues on the same suite",
    )
    league.add_argument("--markdown", type=Path, metavar="TABLE.md", help="write the table")
    league.add_argument(
        "--plot",
        type=Path,
        metavar="LEAGUE.png",
        help="draw the metrics (the suffix names the format: png, pdf, svg...)",
    )
    league.add_argument(
        "--roa",
        type=Path,
        metavar="ROA.png",
        help="also map the region of attraction (a 17 x 9 grid of starts per controller)",
    )
    league.add_argument(
        "--margins",
        action="store_true",
        help="also find each controller's largest tilt, pulse and rider by bisection",
    )
    league.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help="processes (default 0: one per core; 1: in this process)",
    )
    league.add_argument(
        "--cluster",
        metavar="tcp://HOST:PORT",
        help="send the runs to a Dask distributed scheduler (the optional tables stay local)",
    )


def handle(args: argparse.Namespace) -> int:
    """Check every input, then run the league (resuming its results file)."""
    from segway_mj.studies import league as league_mod
    from segway_mj.studies import results
    from segway_mj.studies.images import image_path

    if args.workers < 0:
        raise ScenarioError("--workers", str(args.workers), "must be >= 0")
    if args.cluster is not None:
        from segway_mj.studies import sweep as sweep_mod

        sweep_mod.check_cluster_address(args.cluster)
    suite = league_mod.load_suite(args.suite)
    entrants = league_mod.parse_entrants(args.controllers)
    jobs = league_mod.jobs(suite, entrants)  # every run validated before anything is written
    output = args.output or Path("runs") / f"league-{suite.name}.parquet"
    check_writable(output, "-o")
    if args.markdown is not None:
        check_writable(args.markdown, "--markdown")
    _distinct({"-o": output, "--markdown": args.markdown, "--plot": args.plot, "--roa": args.roa})
    if args.plot is not None:  # the suffix names the format: checked now, as sweep does
        need_matplotlib("--plot", str(args.plot))
        args.plot = image_path(args.plot, "--plot")
    if args.roa is not None:
        need_matplotlib("--roa", str(args.roa))
        args.roa = image_path(args.roa, "--roa")
    with results.locked(output):  # one league or sweep at a time on a results file
        league_mod.check_results_file(output, suite)
        return _league(args, suite, entrants, jobs, output)


def _distinct(paths: dict[str, Path | None]) -> None:
    """Refuse two outputs that name one file: one would overwrite the other."""
    seen: dict[Path, str] = {}
    for flag, path in paths.items():
        if path is None:
            continue
        key = Path(path).absolute().resolve()
        if key in seen:
            raise ScenarioError(
                flag, str(path), f"is also the {seen[key]} output: name another file"
            )
        seen[key] = flag


def _league(
    args: argparse.Namespace, suite: Any, entrants: list[Any], jobs: list[Any], output: Path
) -> int:
    """Run the checked league on ``output`` (held), print its table, write what was asked."""
    from segway_mj.progress import Progress
    from segway_mj.studies import league as league_mod

    bar = Progress(len(jobs))
    with cluster(args.cluster) as client:
        rows, interrupted = league_mod.run_league(
            jobs,
            workers=args.workers,
            output=output,
            suite=suite,
            on_row=lambda done, total: bar.show(done),
            client=client,
        )
    table = league_mod.markdown(suite, rows)
    if not interrupted:
        table += _robustness(args, entrants)
    print(table, end="")
    print(f"results           {output} ({len(rows)} of {len(jobs)} runs)")
    if args.markdown is not None:
        with atomic_output(args.markdown) as tmp:
            tmp.write_text(table, encoding="utf-8")
        print(f"table             {args.markdown}")
    if args.plot is not None and rows:
        league_mod.plot(rows, args.plot, f"segway-mj league: suite {suite.name}")
        print(f"plot              {args.plot}")
    if interrupted:
        return kept_after_stop()
    return EXIT_OK


def _robustness(args: argparse.Namespace, entrants: list[Any]) -> str:
    """The league's optional region-of-attraction and margin tables (Markdown)."""
    from segway_mj.studies import robustness

    text = ""
    if args.roa is not None:
        maps = [robustness.region_of_attraction(e, workers=args.workers) for e in entrants]
        robustness.plot_attraction(maps, args.roa)
        text += "\nRegion of attraction (`paper-fig6a` from a grid of starts, 10 s):\n\n"
        text += robustness.attraction_table(maps) + f"\nMap: {args.roa}\n"
    if args.margins:
        text += "\nRobustness margins:\n\n"
        text += robustness.margins_table(entrants, workers=args.workers)
    return text
