"""Every message that lists the built-in laws takes them from the catalog, and the docs say
what the code does: a sweep, a league and a run import the ``module:Class`` they are given."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from segway_mj import api
from segway_mj.controllers import ControllerLoadError, load_controller_class
from segway_mj.controllers.catalog import LAWS
from segway_mj.scenario import EstimatorSpec, ScenarioError
from segway_mj.sensing.user import make_estimator
from segway_mj.studies import sweep as sweep_mod

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
ALL_LAWS = ", ".join(LAWS)


def test_there_are_more_built_in_laws_than_two():
    assert len(LAWS) > 2 and {"ppc", "lqr", "pid", "mpc"} <= set(LAWS)


@pytest.mark.parametrize("name", ["nope", "PPC", "ppc lqr"])
def test_api_run_of_an_unknown_name_lists_every_built_in_law(name):
    sc = api.load("paper-fig2", duration_s=0.1)
    with pytest.raises(ScenarioError) as caught:
        api.run(sc, name)
    assert f"a built-in law ({ALL_LAWS}) or 'module:Class'" in str(caught.value)


def test_the_loader_lists_every_built_in_law():
    with pytest.raises(ControllerLoadError, match=re.escape(f"a built-in law ({ALL_LAWS})")):
        load_controller_class("nope")


def test_a_scenarios_controller_type_lists_every_built_in_law():
    with pytest.raises(ScenarioError, match=re.escape(f"a built-in law ({ALL_LAWS})")):
        api.load("paper-fig2", {"controller.type": "nope"})


@pytest.mark.parametrize("value", ["3", "true", '["ppc"]'])
def test_a_sweeps_controller_that_is_not_a_name_lists_every_built_in_law(tmp_path, value):
    spec = tmp_path / "bad.toml"
    spec.write_text(f'base = "paper-fig2"\ncontroller = {value}\n[grid]\n"plant.m" = [60.0]\n')
    with pytest.raises(ScenarioError, match=re.escape(f"a built-in law ({ALL_LAWS})")):
        sweep_mod.load(spec)


def test_a_sweep_takes_any_built_in_law_and_a_module_class(tmp_path):
    for controller in ("pid", "segway_mj.envs.policy:Replay"):
        spec = tmp_path / "ok.toml"
        spec.write_text(
            f'base = "paper-fig2"\ncontroller = "{controller}"\n[grid]\n"plant.m" = [60.0]\n'
        )
        assert sweep_mod.load(spec).controller == controller


def test_an_estimator_that_is_not_a_class_does_not_list_the_laws():
    with pytest.raises(ControllerLoadError) as caught:
        make_estimator(EstimatorSpec(type="kalman"))
    text = str(caught.value)
    assert text.startswith("estimator 'kalman': expected 'module:Class'")
    assert "ppc" not in text and "lqr" not in text


def test_the_docs_list_no_stale_two_law_rule():
    stale = ["'ppc', 'lqr' or", "must be 'ppc' or 'lqr'", "a sweep runs ppc or lqr", "ppc or lqr"]
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        for phrase in stale:
            assert phrase not in text, f"{path.name}: {phrase!r}"


def test_the_docs_never_say_a_sweep_does_not_import_user_code():
    for path in DOCS:
        text = " ".join(path.read_text(encoding="utf-8").split())
        assert "which runs only `ppc`" not in text, path.name
        for sentence in re.split(r"(?<=\.)\s", text):
            if "never import" in sentence:  # what does not run a module:Class
                assert "sweep" not in sentence and "league" not in sentence, sentence
    page = " ".join((ROOT / "docs" / "scenario-format.md").read_text(encoding="utf-8").split())
    assert "`sweep` (to learn whether the class offers a compiled law" in page
