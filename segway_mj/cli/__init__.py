"""The ``segway-mj`` command line: list, run and check scenarios; replay and recover logs.

One module per command (its options and its handler); :mod:`segway_mj.cli.app` builds the
parser from them and dispatches. ``segway_mj.cli:main`` is the console entry point."""

from __future__ import annotations

from segway_mj.cli.app import main

__all__ = ["main"]
