"""``segway-mj recover``: an MCAP log whose writer was killed, salvaged into a finished file."""

from __future__ import annotations

import argparse
from pathlib import Path

from segway_mj.cli.common import EXIT_FAILED, EXIT_OK, Subparsers, check_writable, one_line


def add_parser(sub: Subparsers) -> None:
    """The ``recover`` subcommand and its options."""
    recover = sub.add_parser(
        "recover", help="salvage an MCAP log whose writer was killed into a finished file"
    )
    recover.add_argument("broken", type=Path, metavar="BROKEN.mcap")
    recover.add_argument("-o", "--output", type=Path, required=True, metavar="FIXED.mcap")


def handle(args: argparse.Namespace) -> int:
    """Copy every whole message of the broken log into the output; say how many per topic
    (none: say so, write nothing, exit 1)."""
    from segway_mj.logs.mcap.read import NothingRecovered, recover

    check_writable(args.output, "-o")
    try:
        kept = recover(args.broken, args.output)
    except NothingRecovered as exc:
        print(one_line(exc))  # a result, not bad input: the summary line, exit 1
        return EXIT_FAILED
    total = sum(kept.values())
    per_topic = ", ".join(f"{topic} {n}" for topic, n in sorted(kept.items()))
    print(f"recovered {total} messages ({per_topic}) into {args.output}")
    return EXIT_OK
