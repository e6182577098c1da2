"""The command line answers at once: --help, list and a refusal of bad input import none of
the heavy packages (the compiler of the laws, the solvers, the viewers, the studies' tools).
What that saves in seconds is tools/bench.py startup's to measure; this says what is loaded."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = (
    "numba",
    "llvmlite",
    "scipy",
    "osqp",
    "optuna",
    "control",
    "rerun",
    "pyarrow",
    "dask",
    "matplotlib",
    "gymnasium",
    "mcap",
    "segway_mj.native.kernel",
    "segway_mj.sim",
)

PROBE = """
import json, sys
from segway_mj.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
heavy = json.loads({heavy!r})
print(json.dumps({{"code": code, "loaded": [m for m in heavy if m in sys.modules]}}))
"""


def loaded_by(*argv: str, cwd: Path) -> tuple[int, list[str]]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(heavy=json.dumps(HEAVY)), *argv],
        capture_output=True, text=True, cwd=cwd, timeout=300, check=False,
    )  # fmt: skip
    got = json.loads(out.stdout.strip().splitlines()[-1])
    return got["code"], got["loaded"]


@pytest.mark.parametrize(
    ("argv", "code"),
    [
        (("--help",), 0),
        (("--version",), 0),
        (("list",), 0),
        (("run", "nope"), 2),
        (("check", "paper-fig2", "--set", "plant.m=-1"), 2),
        (("run", "bad.toml"), 2),
        (("sweep", "--help"), 0),
    ],
)
def test_answers_without_importing_the_heavy_packages(
    argv: tuple[str, ...], code: int, tmp_path: Path
) -> None:
    (tmp_path / "bad.toml").write_text('name = "bad"\nduration_s = -1.0\n', encoding="utf-8")
    got, loaded = loaded_by(*argv, cwd=tmp_path)
    assert got == code
    assert loaded == [], f"segway-mj {' '.join(argv)} imported {loaded}"


def test_a_run_does_import_the_loop(tmp_path: Path) -> None:
    """The probe sees imports (it is not blind): a run loads the compiled loop."""
    got, loaded = loaded_by(
        "run", "paper-fig2", "--no-log", "--set", "duration_s=0.1", cwd=tmp_path
    )
    assert got == 1  # too short to settle
    assert {"numba", "segway_mj.native.kernel", "segway_mj.sim"} <= set(loaded)
