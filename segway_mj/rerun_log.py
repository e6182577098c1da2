"""The Rerun sink's names that the command line imports from here.

temporary: the old path while the command line and studies move; the recording lives in
:mod:`segway_mj.logs.rerun`.
"""

from __future__ import annotations

from segway_mj.logs.rerun.sink import RerunSink
from segway_mj.logs.rerun.viewer import display_problem, reachable, spawn_viewer

__all__ = ["RerunSink", "display_problem", "reachable", "spawn_viewer"]
