"""The shipped scenarios (``scenarios/*.toml``) and loading one by name or path."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from segway_mj.resources import resource_dir
from segway_mj.scenario.overrides import load_raw
from segway_mj.scenario.reader import ScenarioError
from segway_mj.scenario.record import Scenario

SCENARIO_DIR = resource_dir("scenarios")


def known_scenarios(directory: Path = SCENARIO_DIR) -> dict[str, Path]:
    return {p.stem: p for p in sorted(directory.glob("*.toml"))}


def resolve_path(ref: str, directory: Path = SCENARIO_DIR, kind: str = "scenario") -> Path:
    """A name from the registry folder, or a path to a TOML file."""
    if ref.endswith(".toml") or "/" in ref:
        path = Path(ref)
        if not path.is_file():
            raise ScenarioError(ref, "file", f"no such {kind} file")
        return path
    known = known_scenarios(directory)
    if ref not in known:
        raise ScenarioError(ref, "name", f"unknown {kind} (known: {', '.join(known)})")
    return known[ref]


def read_toml(path: Path) -> tuple[str, dict[str, Any]]:
    """The file's text and its parsed table; unreadable or malformed input is a ScenarioError."""
    source = str(path)
    try:
        # utf-8-sig: an editor's byte-order mark is not part of the TOML.
        text = path.read_text(encoding="utf-8-sig")
        return text, tomllib.loads(text)
    except OSError as exc:
        raise ScenarioError(source, "file", f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ScenarioError(source, "file", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise ScenarioError(
            source, "toml", f"malformed TOML: {exc}", int(m.group(1)) if m else None
        ) from None


def load(
    ref: str | Path,
    overrides: list[str] | tuple[str, ...] = (),
    *,
    controller: str | None = None,
    directory: Path = SCENARIO_DIR,
) -> Scenario:
    """Load, override and validate a scenario; raises :class:`ScenarioError` on bad input."""
    path = Path(ref) if isinstance(ref, Path) else resolve_path(ref, directory)
    text, raw = read_toml(path)
    return load_raw(raw, str(path), text, overrides, controller=controller)


def load_all(directory: Path = SCENARIO_DIR) -> list[Scenario]:
    return [load(p, directory=directory) for p in known_scenarios(directory).values()]
