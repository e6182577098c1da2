"""Test-wide setup: Rerun's tools never try to reach the network from here."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest


def rerun_binary() -> str:
    """The ``rerun`` CLI of this environment."""
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert exe is not None, "rerun is not installed (pip install -e '.[dev]')"
    return exe


@pytest.fixture(scope="session", autouse=True)
def _rerun_analytics_off() -> None:
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent))
    if exe is not None:
        subprocess.run([exe, "analytics", "disable"], capture_output=True, timeout=60, check=False)


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """The property tests' figures (README, "Reliability"), whatever -s says."""
    import reliability

    if not reliability.TALLY:
        return
    figures = ", ".join(f"{k} {reliability.TALLY[k]}" for k in reliability.TALLY_ORDER)
    terminalreporter.write_line(f"reliability: {figures}")
    cache = getattr(terminalreporter.config, "cache", None)  # absent with -p no:cacheprovider
    if cache is not None:
        cache.set("segway-mj/reliability", dict(reliability.TALLY))
