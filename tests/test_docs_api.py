"""docs/public-api.md names what is stable: every Python name it lists imports, every
environment id it lists is registered, and every name the package exports is listed."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGE = (ROOT / "docs" / "public-api.md").read_text(encoding="utf-8")


def section(title: str) -> str:
    return PAGE.split(f"\n## {title}\n", 1)[1].split("\n## ", 1)[0]


def bullets(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("- ")]


NAMES = [
    name
    for line in bullets(section("Python names"))
    for name in re.findall(r"`(segway_mj(?:\.\w+)*)`", line.split(":", 1)[0])
]
ENV_IDS = [re.match(r"- `([^`]+)`", line).group(1) for line in bullets(section("Environment ids"))]


def resolve(dotted: str) -> object:
    """``segway_mj.a.b.C``: the longest importable module, then attributes."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError as exc:
            if exc.name is None or not dotted.startswith(exc.name):
                raise  # a dependency missing, not the documented module
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def test_the_page_lists_names_and_ids():
    assert len(NAMES) >= 20 and "segway_mj.api.run" in NAMES
    assert ENV_IDS == ["SegwayMJ-v0"]


@pytest.mark.parametrize("name", NAMES)
def test_every_documented_name_imports(name):
    if name.startswith("segway_mj.envs"):
        pytest.importorskip("gymnasium")
    assert resolve(name) is not None


def test_every_export_is_documented():
    import segway_mj
    from segway_mj import api

    listed = set(NAMES)
    assert {f"segway_mj.{n}" for n in segway_mj.__all__} <= listed
    assert {f"segway_mj.api.{n}" for n in api.__all__} <= listed


def test_every_documented_environment_id_is_registered():
    gym = pytest.importorskip("gymnasium")
    import segway_mj.envs

    for env_id in ENV_IDS:
        assert env_id in gym.registry, env_id
    assert segway_mj.envs.ENV_ID in ENV_IDS
