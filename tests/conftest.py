"""Test-wide setup: Rerun's tools never try to reach the network from here; the compiled
code is in numba's cache before the first test."""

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


@pytest.fixture(scope="session", autouse=True)
def _compiled_code_cached() -> None:
    """Compile the laws and the loop once, before any test: numba caches them on disk, so
    the CLI processes the tests start load them in a second instead of compiling (the first
    compile, on a fresh checkout, takes about half a minute)."""
    from segway_mj import scenario
    from segway_mj.batch import simulate_batch
    from segway_mj.sim import simulate

    sc = scenario.load("paper-fig2", ["duration_s=0.01"])
    for controller in ("ppc", "lqr"):
        run = scenario.load("paper-fig2", ["duration_s=0.01"], controller=controller)
        for hook in ("loop", "callback"):
            simulate(run, hook=hook)
    simulate_batch([sc, sc], nthread=2)

    class Zero:  # a Python controller: the kernels of the Python path
        def reset(self, *, control_period: float) -> None:
            pass

        def __call__(self, *state: float) -> float:
            return 0.0

    for hook in ("loop", "callback"):
        simulate(sc, controller=Zero(), hook=hook)
    from segway_mj import _cache

    _cache.mark_compiled()  # the CLI processes the tests start find the laws compiled


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """The property tests' figures (docs/reliability.md), whatever -s says."""
    import reliability

    if not reliability.TALLY:
        return
    figures = ", ".join(f"{k} {reliability.TALLY[k]}" for k in reliability.TALLY_ORDER)
    terminalreporter.write_line(f"reliability: {figures}")
    cache = getattr(terminalreporter.config, "cache", None)  # absent with -p no:cacheprovider
    if cache is not None:
        cache.set("segway-mj/reliability", dict(reliability.TALLY))
