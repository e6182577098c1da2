"""The house keeps its shape: the layers hold (import-linter's contracts in pyproject.toml:
no upward import, no cycle between layers, the laws and the tables free of MuJoCo, nothing
importing the command line), no function is longer than a page, no module longer than 600
lines but the compiled kernel."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "segway_mj"
MAX_FUNCTION, MAX_MODULE = 80, 600
# The compiled kernel: every stage's numba code inlined into one step body (and its three
# drivers) must live in one module for numba to inline it; it is the one exception.
LONG_MODULES = {"native/kernel.py"}


def lint_imports(*args: str) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    return subprocess.run(
        [exe, "--no-cache", *args], cwd=ROOT, capture_output=True, text=True, timeout=600,
        check=False,
    )  # fmt: skip


def test_the_layering_contracts_hold() -> None:
    out = lint_imports()
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout


def test_the_contracts_catch_an_import_they_forbid(tmp_path: Path) -> None:
    """The checker is not vacuous: a contract forbidding an import the run loop really
    makes (sim -> the compiled kernel) is reported broken."""
    config = tmp_path / "contracts.ini"
    config.write_text(
        "[importlinter]\nroot_package = segway_mj\n\n"
        "[importlinter:contract:upside-down]\nname = the run loop below the kernel\n"
        "type = layers\nlayers =\n    segway_mj.native\n    segway_mj.sim\n",
        encoding="utf-8",
    )
    out = lint_imports("--config", str(config))
    assert out.returncode != 0
    assert "segway_mj.sim" in out.stdout and "BROKEN" in out.stdout.upper()


def _sources() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def test_no_function_is_longer_than_a_page() -> None:
    long = []
    for path in _sources():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                if n > MAX_FUNCTION:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {n} lines")
    assert not long, "\n".join(long)


def test_no_module_is_longer_than_600_lines() -> None:
    long = []
    for path in _sources():
        rel = path.relative_to(PACKAGE).as_posix()
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_MODULE and rel not in LONG_MODULES:
            long.append(f"{rel}: {n} lines")
    assert not long, "\n".join(long)
