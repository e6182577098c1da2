"""The compile notice: what a command says on stderr while the laws are being compiled."""

from __future__ import annotations

import sys
from typing import Any


def compile_notice() -> Any:
    """Before the first run after an install or an upgrade: says on stderr that the laws are
    being compiled for this machine (numba caches them on disk). Returns the function to call
    once they are (it says how long it took)."""
    from segway_mj import _cache

    if _cache.compiled():
        return lambda: None
    import time

    print(
        "segway-mj: compiling the laws for this machine (once after an install or an "
        "upgrade: about a minute)...",
        file=sys.stderr,
        flush=True,
    )
    start = time.monotonic()
    said: list[bool] = []

    def done() -> None:  # once, however many runs call it (check: one per scenario)
        if said:
            return
        said.append(True)
        _cache.mark_compiled()
        print(f"segway-mj: compiled in {time.monotonic() - start:.0f} s", file=sys.stderr)

    return done
