"""Values a test stores per engine: the last bits of a trajectory move between MuJoCo
releases (4.1 against 4.0.1), and an LQR's with SciPy's Riccati solver, so a bit-identity
check keeps one table per (MuJoCo, SciPy) pair it was recorded on (the lock's, and the lock's
with MuJoCo at the range's lower bound), and a pair it has no table for skips that check
(saying so) instead of failing on bits that moved."""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path
from typing import TypeVar

import pytest

T = TypeVar("T")


def engine() -> str:
    """The installed pair, as the tables' keys name it: ``"mujoco 4.1.0 scipy 1.17.1"``."""
    return f"mujoco {metadata.version('mujoco')} scipy {metadata.version('scipy')}"


LOCK = Path(__file__).resolve().parent.parent / "requirements.lock"


def locked(dist: str) -> str | None:
    """The version ``requirements.lock`` pins ``dist`` at (None: not pinned there)."""
    found = re.search(rf"^{re.escape(dist)}==([^\s;]+)", LOCK.read_text(encoding="utf-8"), re.M)
    return found.group(1) if found else None


def on_the_lock() -> None:
    """Skip unless MuJoCo and SciPy are the lock's: every figure the docs quote is measured on
    the lock's versions (another engine, the range's lower bound included, moves last digits
    of them while its verdicts stay: tools/engine_matrix.py)."""
    for dist in ("mujoco", "scipy"):
        if metadata.version(dist) != locked(dist):
            pytest.skip(
                f"the docs' figures are measured on the lock's {dist} {locked(dist)}, "
                f"this is {metadata.version(dist)}"
            )


def stored(table: dict[str, T]) -> T:
    """``table``'s entry for the installed engine (skips the test without one)."""
    here = engine()
    if here not in table:
        pytest.skip(f"no values recorded on {here} (recorded: {'; '.join(table)})")
    return table[here]
