"""The logs of a run: its MCAP file (:mod:`segway_mj.logs.mcap`), its Rerun recording
(:mod:`segway_mj.logs.rerun`) and what both draw of a 3D run (:mod:`segway_mj.logs.draw`).

Nothing is imported here until it is asked for: the sinks' encoders and viewers load only
when a run logs. :func:`read_log` and :func:`read_signals` read a logged run back (the
public way to read a log from Python; they are :mod:`segway_mj.logs.mcap.read`'s).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from segway_mj.logs.mcap.read import read_log, read_signals

__all__ = ["read_log", "read_signals"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from segway_mj.logs.mcap import read

        return getattr(read, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
