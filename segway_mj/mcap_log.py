"""The MCAP log's names that the command line and the studies import from here.

temporary: the old path while the command line and studies move; the log lives in
:mod:`segway_mj.logs.mcap`.
"""

from __future__ import annotations

from segway_mj.logs.mcap.read import read_log, recover
from segway_mj.logs.mcap.schema import json_text as _json
from segway_mj.logs.mcap.sink import McapSink

__all__ = ["McapSink", "_json", "read_log", "recover"]
