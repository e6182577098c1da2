"""``segway-mj figures``: the paper's Figs. 2-7, drawn as PNGs, with a reproduction report."""

from __future__ import annotations

import argparse
from pathlib import Path

from segway_mj.cli.common import EXIT_OK, Subparsers, check_writable, need_matplotlib


def add_parser(sub: Subparsers) -> None:
    """The ``figures`` subcommand and its options."""
    figures = sub.add_parser(
        "figures", help="run what the paper's Figs. 2-7 need and draw them (PNG), with a report"
    )
    figures.add_argument(
        "--out",
        type=Path,
        default=Path("figures"),
        metavar="DIR",
        help="folder for the PNGs (default: ./figures)",
    )
    figures.add_argument(
        "--report",
        type=Path,
        nargs="?",
        const=Path("reproduction.md"),
        metavar="PATH",
        help="also write the reproduction report (default PATH: ./reproduction.md)",
    )
    figures.add_argument(
        "--fast", action="store_true", help="shortened runs (5 s, 17 s for Fig. 7): a quick look"
    )


def handle(args: argparse.Namespace) -> int:
    """Run and draw the figures; print each file written."""
    need_matplotlib("figures", "the figures")
    from segway_mj.studies.figures import FIGURES, main_figures

    check_writable(args.out, "--out", folder=True)
    for figure in FIGURES:  # each PNG replaces a file of the same name, and nothing else
        check_writable(args.out / figure.file, "--out")
    if args.report is not None:
        check_writable(args.report, "--report")
    files, _ = main_figures(args.out, fast=args.fast, report_path=args.report)
    for key, path in files.items():
        if isinstance(path, Path):
            print(f"{key:12s} {path}")
    print(f"max |theta(MuJoCo) - theta(Eq. 1)| = {files['eq1_max_dtheta_deg']:.3f} deg")
    if args.report is not None:
        print(f"report       {args.report}")
    return EXIT_OK
