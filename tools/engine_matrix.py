"""Every shipped scenario's `check` verdict on the range's two ends, side by side.

    python tools/engine_matrix.py [--lower-venv .venv-lower] [SCENARIO ...]

The lock (``requirements.lock``) is what this interpreter has installed; the lower bound is
the same lock with MuJoCo at the range's floor (pyproject's ``mujoco>=...``), installed into
``--lower-venv`` (made on first use, with ``pip install -c``). Each column is one
``segway-mj check`` of every scenario (their ensembles included) in that environment. The
script exits 1 if a verdict differs between the two. Its table is the one between the
``<!-- engine-matrix -->`` markers of docs/versions.md.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements.lock"


def lower_bound() -> str:
    """The floor of pyproject's mujoco range (``mujoco>=4.0.1,<4.2`` -> ``4.0.1``)."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    found = re.search(r'"mujoco>=([0-9.]+)', text)
    if found is None:
        raise SystemExit("pyproject.toml gives mujoco no lower bound")
    return found.group(1)


def lower_constraints(version: str) -> str:
    """The lock's pins with the MuJoCo packages at ``version``."""
    keep = [
        line
        for line in LOCK.read_text(encoding="utf-8").splitlines()
        if line and not line.startswith((" ", "#")) and not line.startswith("mujoco")
    ]
    pins = [f"{dist}=={version}" for dist in ("mujoco", "mujoco-core", "mujoco-studio")]
    return "\n".join([*keep, *pins]) + "\n"


def ensure_lower(venv: Path, version: str) -> Path:
    python = venv / "bin" / "python"
    if python.exists():
        return python
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
        f.write(lower_constraints(version))
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "-c", f.name, "-e", f"{ROOT}[dev]"],
        check=True,
    )
    return python


def engine(python: Path | str) -> str:
    out = subprocess.run(
        [str(python), "-c", "import mujoco; print(mujoco.__version__)"],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return out.stdout.strip()


def verdicts(python: Path | str, names: list[str]) -> dict[str, str]:
    """scenario -> "pass" / "FAIL" (with the ensemble's share where there is one)."""
    out = subprocess.run(
        [str(python), "-m", "segway_mj.cli", "check", *names],
        check=False, capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    if out.returncode not in (0, 1):
        raise SystemExit(f"{python}: segway-mj check failed: {out.stderr.strip()}")
    got = {}
    for line in out.stdout.splitlines()[1:-1]:
        cells = line.split()
        share = re.search(r"(\d+/\d+) copies pass", line)
        got[cells[0]] = cells[2] + (f" {share.group(1)}" if share else "")
    return got


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", help="default: every shipped scenario")
    ap.add_argument("--lower-venv", type=Path, default=ROOT / ".venv-lower")
    args = ap.parse_args(argv)
    names = args.scenarios or sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
    lower = ensure_lower(args.lower_venv, lower_bound())
    columns = {
        f"mujoco {engine(lower)} (lower bound)": verdicts(lower, names),
        f"mujoco {engine(sys.executable)} (lock)": verdicts(sys.executable, names),
    }
    (a, left), (b, right) = columns.items()
    width = max(len(n) for n in names)
    print(f"| {'scenario':{width}s} | {a} | {b} | same |")
    print(f"|{'-' * (width + 2)}|{'-' * (len(a) + 2)}|{'-' * (len(b) + 2)}|------|")
    differ = 0
    for name in names:
        x, y = left.get(name, "?"), right.get(name, "?")
        same = x.split()[0] == y.split()[0]
        differ += not same
        print(f"| {name:{width}s} | {x:{len(a)}s} | {y:{len(b)}s} | {'yes' if same else 'NO':4s} |")
    print(f"\n{len(names) - differ} of {len(names)} verdicts the same on both")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
