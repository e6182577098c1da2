"""``segway-mj analyze``: a linear law's loop on a scenario's plant (poles, margins, Bode)."""

from __future__ import annotations

import argparse
from pathlib import Path

from segway_mj.cli.common import (
    EXIT_OK,
    Subparsers,
    load,
    need_matplotlib,
    scenario_options,
)


def add_parser(sub: Subparsers) -> None:
    """The ``analyze`` subcommand and its options."""
    analyze = sub.add_parser(
        "analyze",
        help="a linear law's loop on a scenario's plant: poles, margins, Bode plot",
    )
    analyze.add_argument("scenario", metavar="NAME|FILE.toml")
    scenario_options(analyze)
    analyze.add_argument(
        "--plot",
        type=Path,
        metavar="BODE.png",
        help="draw the loop's Bode plot (the suffix names the format: png, pdf, svg...)",
    )


def handle(args: argparse.Namespace) -> int:
    """Print the loop's report; draw its Bode plot if asked."""
    from segway_mj.studies import analysis

    sc = load(args.scenario, args)
    if args.plot is not None:  # the suffix names the format, checked before any work
        from segway_mj.studies.images import image_path

        need_matplotlib("--plot", str(args.plot))
        args.plot = image_path(args.plot, "--plot")
    result = analysis.analyze(sc)
    print(analysis.report(result, sc), end="")
    if args.plot is not None:
        analysis.bode(result, args.plot, f"{sc.controller.type} on {sc.name}: loop at the motor")
        print(f"bode plot           {args.plot}")
    return EXIT_OK
