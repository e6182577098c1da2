"""``segway-mj list``: the scenarios, one a line: name, tags, description."""

from __future__ import annotations

import argparse

from segway_mj import scenario as scenario_mod
from segway_mj.cli.common import EXIT_OK, Subparsers, load_registry
from segway_mj.scenario import ScenarioError


def add_parser(sub: Subparsers) -> None:
    """The ``list`` subcommand (no options)."""
    sub.add_parser("list", help="list the scenarios: name, tags, description")


def handle(args: argparse.Namespace) -> int:
    """Print every scenario of the folder that loads."""
    scenarios = load_registry()
    if not scenarios:
        raise ScenarioError(
            str(scenario_mod.SCENARIO_DIR), "scenarios", "no *.toml file here that loads"
        )
    width = max(len(s.name) for s in scenarios)
    tags_w = max(len(",".join(s.tags)) for s in scenarios)
    for s in scenarios:
        print(f"{s.name:{width}s}  {','.join(s.tags):{tags_w}s}  {s.description}")
    return EXIT_OK
