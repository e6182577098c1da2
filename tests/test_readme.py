"""The README's and the docs' promises hold: the README's commands, the example
controllers of docs/laws.md, the error lines of docs/commands.md, the scenario table of
docs/scenarios.md; the README stays a front page."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from engine import on_the_lock

from segway_mj.cli import main

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")


def page(name: str) -> str:
    """The text of docs/NAME."""
    return (ROOT / "docs" / name).read_text(encoding="utf-8")


def code_blocks(lang: str, text: str = README) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def test_first_screen_has_install_run_and_test_commands():
    first = code_blocks("bash")[:2]
    assert "pip install -c requirements.lock -e '.[dev]'" in first[0]  # the versions tested
    assert "segway-mj run paper-fig2" in first[0]
    assert first[1].strip() == "pytest"
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert ci.strip().splitlines()[-1] == first[1].strip()  # CI runs exactly that command


def test_the_readme_is_a_front_page_with_both_commands_on_its_first_screen():
    lines = README.splitlines()
    assert len(lines) <= 300, f"README.md has {len(lines)} lines: move text into docs/"
    screen = "\n".join(lines[:40])
    first = code_blocks("bash")[:2]
    assert f"```bash\n{first[0]}```" in screen and f"```bash\n{first[1]}```" in screen


def test_the_pd_example_runs_through_a_scenario(tmp_path, monkeypatch, capsys):
    source = next(b for b in code_blocks("python", page("laws.md")) if "class PD" in b)
    (tmp_path / "my_pd.py").write_text(source, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["check", "paper-fig6a", "--controller", "my_pd:PD"]) == 0
    assert "my_pd:PD" in capsys.readouterr().out
    code = main(
        [
            "run",
            "paper-fig6a",
            "--controller",
            "my_pd:PD",
            "--set",
            "controller.custom.kv=10",
            "--out",
            str(tmp_path / "runs"),
        ]
    )
    assert code == 0
    assert len(list((tmp_path / "runs").glob("*.mcap"))) == 1


@pytest.mark.parametrize(
    "example",
    re.findall(
        r"\$ (segway-mj run paper-fig2 --set [^\n]+)\n"
        r"(segway-mj: error: [^\n]+)",
        page("commands.md"),
    ),
)
def test_documented_error_lines_are_what_the_cli_prints(example, capsys):
    command, expected = example
    assert main(command.split()[1:]) == 2
    assert capsys.readouterr().err.strip() == expected


def test_the_scenario_table_is_current():
    from segway_mj.report import scenario_table

    on_the_lock()
    assert scenario_table() in page("scenarios.md"), (
        "run: python tools/refresh_docs.py --tables (or tools/scenario_table.py, paste into "
        "docs/scenarios.md)"
    )


def test_the_compiled_pd_example_runs_natively_like_its_python_twin(tmp_path, monkeypatch):
    """The compiled PD of docs/laws.md: the same run as the Python PD, bit for bit, on every hook;
    in a sweep it runs on threads (no process pool) and gives the single runs' rows."""
    import numpy as np

    from segway_mj import scenario
    from segway_mj.batch import is_compiled
    from segway_mj.sim import STATE_FIELDS, simulate
    from segway_mj.studies import sweep as sweep_mod

    python_pd, fast_pd = (b for b in code_blocks("python", page("laws.md")) if "class PD" in b)
    (tmp_path / "my_pd.py").write_text(python_pd, encoding="utf-8")
    (tmp_path / "my_fast_pd.py").write_text(fast_pd, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    import my_fast_pd
    import my_pd

    sc = scenario.load("paper-fig6a", ["duration_s=4"])
    ref = simulate(sc, controller=my_pd.PD())
    for hook in ("loop", "callback"):
        run = simulate(sc, controller=my_fast_pd.PD(), hook=hook)
        assert run.stats == ref.stats
        for name in STATE_FIELDS:
            np.testing.assert_array_equal(run.log[name], ref.log[name], err_msg=name)
    fast = scenario.load("paper-fig6a", ["duration_s=4"], controller="my_fast_pd:PD")
    assert is_compiled(fast) and not is_compiled(
        scenario.load("paper-fig6a", controller="my_pd:PD")
    )
    (tmp_path / "s.toml").write_text(
        'name = "s"\nbase = "paper-fig6a"\ncontroller = "my_fast_pd:PD"\nset = ["duration_s=4"]\n'
        '[grid]\n"controller.custom.kv" = [10.0, 30.0]\n',
        encoding="utf-8",
    )
    spec = sweep_mod.load(tmp_path / "s.toml")
    rows = sweep_mod.run_sweep(
        spec, tmp_path / "s.parquet", sweep_mod.local_runner(0), progress=False
    )
    for r, sc in zip(rows["rows"], sweep_mod.scenarios(spec), strict=True):
        st = simulate(sc, controller=my_pd.PD(**dict(sc.controller.custom))).stats
        assert (r["settle_time"], r["peak_abs_tau"]) == (st.settle_time, st.peak_abs_tau)
