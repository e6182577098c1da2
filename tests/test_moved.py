"""The studies' old names (``segway_mj.sweep``...) still import, for one more release: each
gives the very module at its new name under ``segway_mj.studies`` with a DeprecationWarning
that names it, in every import form; a name that never existed still fails. Each check runs in
a fresh interpreter: an import is answered once per process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from segway_mj import _moved

ROOT = Path(__file__).resolve().parent.parent

# Each old name and a name its module defines (for ``from segway_mj.OLD import NAME``).
OLD = {
    "sweep": "run_sweep",
    "league": "load_suite",
    "metrics": "metrics",
    "figures": "main_figures",
    "tune": "check_controller",
    "robustness": "region_of_attraction",
    "analysis": "linear_gain",
    "results": "parts_dir",
    "mcap_log": "read_log",
}

# One interpreter per import form, each importing every old name: a probe script written out
# line by line, so that each warning can be checked to point at its import's line.
HEAD = """
import importlib, json, sys, warnings
from segway_mj._moved import MOVED

out = {}


def record(old, caught, got, line):
    new = importlib.import_module(MOVED[f"segway_mj.{old}"])
    out[old] = {
        "same": got(new) and sys.modules[f"segway_mj.{old}"] is new,
        "spec": new.__spec__.name,
        "line": line,
        "warnings": [[w.category.__name__, str(w.message), w.filename, w.lineno] for w in caught],
    }
"""

FORMS = {
    "import": ("import segway_mj.{old}", "lambda new: segway_mj.{old} is new"),
    "from-module": (
        "from segway_mj.{old} import {attr}",
        "lambda new: {attr} is new.{attr}",
    ),
    "from-package": ("from segway_mj import {old}", "lambda new: {old} is new"),
}


def probe(form: str) -> str:
    """The probe script of one import form."""
    lines = HEAD.splitlines()
    statement, check = FORMS[form]
    for old, attr in OLD.items():
        lines += [
            "with warnings.catch_warnings(record=True) as caught:",
            '    warnings.simplefilter("always")',
            "    " + statement.format(old=old, attr=attr),
            f"record({old!r}, caught, {check.format(old=old, attr=attr)}, {len(lines) + 3})",
        ]
    return "\n".join([*lines, "print(json.dumps(out))", ""])


def python(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=cwd, timeout=600, check=False
    )


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """What each import form of every old name gave, from a probe script (a file: the
    warnings must point at it)."""
    folder = tmp_path_factory.mktemp("moved")
    got = {}
    for form in FORMS:
        script = folder / f"{form}.py"
        script.write_text(probe(form), encoding="utf-8")
        proc = python(str(script))
        assert proc.returncode == 0, proc.stderr
        got[form] = {"probe": str(script), **json.loads(proc.stdout.strip().splitlines()[-1])}
    return got


@pytest.mark.parametrize("form", sorted(FORMS))
@pytest.mark.parametrize("old", sorted(OLD))
def test_an_old_name_gives_the_new_module_with_a_deprecation_warning(
    imported: dict[str, dict[str, Any]], form: str, old: str
) -> None:
    got = imported[form][old]
    new = _moved.MOVED[f"segway_mj.{old}"]
    assert got["same"], f"segway_mj.{old} is not the module {new}"
    assert got["spec"] == new  # the module keeps its own name
    (warning,) = got["warnings"]  # one warning, for the old name only
    category, text, filename, lineno = warning
    assert category == "DeprecationWarning"
    assert text == _moved.message(f"segway_mj.{old}", new)
    assert new in text and "next release" in text
    # It points at the line that asked for the old name, not at the import system.
    assert (filename, lineno) == (imported[form]["probe"], got["line"])


def test_an_error_filter_refuses_the_old_name_and_not_the_new() -> None:
    proc = python("-W", "error::DeprecationWarning", "-c", "import segway_mj.sweep")
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert last == "DeprecationWarning: " + _moved.message(
        "segway_mj.sweep", "segway_mj.studies.sweep"
    )
    proc = python("-W", "error::DeprecationWarning", "-c", "from segway_mj import league")
    assert proc.returncode != 0 and "segway_mj.studies.league" in proc.stderr
    new = "from segway_mj.studies import sweep, league; import segway_mj.studies.results"
    proc = python("-W", "error::DeprecationWarning", "-c", new)
    assert proc.returncode == 0, proc.stderr


def test_a_script_shows_the_warning_by_default(tmp_path: Path) -> None:
    """Python shows a DeprecationWarning by default when ``__main__`` triggers it: the
    warning is attributed to the script's import line."""
    script = tmp_path / "old.py"
    script.write_text("from segway_mj.sweep import run_sweep\n", encoding="utf-8")
    proc = python(str(script))
    assert proc.returncode == 0, proc.stderr
    assert f"{script}:1: DeprecationWarning: segway_mj.sweep moved to" in proc.stderr


UNKNOWN = """
import importlib, json, sys
import segway_mj

errors = []
for code in (
    "import segway_mj.nope",
    "from segway_mj import nope",
    "segway_mj.nope",
    "from segway_mj.sweep import nope",
    "import segway_mj.sweep.nope",
    "import segway_mj.studies.nope",
):
    try:
        exec(code)
    except (ImportError, AttributeError) as exc:
        errors.append(type(exc).__name__)
    else:
        errors.append(None)
print(json.dumps(errors))
"""


def test_a_name_that_never_existed_still_fails() -> None:
    proc = python("-W", "ignore::DeprecationWarning", "-c", UNKNOWN)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == [
        "ModuleNotFoundError",
        "ImportError",
        "AttributeError",
        "ImportError",
        "ModuleNotFoundError",
        "ModuleNotFoundError",
    ]


STARTUP = """
import json, sys
import segway_mj
from segway_mj.cli import main
try:
    main(["--help"])
except SystemExit:
    pass
print(json.dumps(sorted(m for m in sys.modules if m.startswith("segway_mj.studies"))))
"""


def test_the_old_names_import_no_study_until_asked_for() -> None:
    proc = python("-W", "error::DeprecationWarning", "-c", STARTUP)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []


def test_new_name_maps_old_names_and_names_under_them() -> None:
    assert _moved.new_name("segway_mj.sweep") == "segway_mj.studies.sweep"
    assert _moved.new_name("segway_mj.sweep.spec") == "segway_mj.studies.sweep.spec"
    assert _moved.new_name("segway_mj.studies.sweep") is None
    assert _moved.new_name("segway_mj.sweeps") is None
    assert _moved.new_name("segway_mj") is None
    assert _moved.new_name("sweep") is None
