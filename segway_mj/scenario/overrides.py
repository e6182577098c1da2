"""Overrides: ``--set KEY=VALUE`` applied to a raw scenario table, ``--set-file`` overlays,
``--controller``, and loading a raw table with them (errors named by the override that
caused them)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from segway_mj.scenario.parse import _parse
from segway_mj.scenario.reader import _SCALARS, ScenarioError
from segway_mj.scenario.record import Scenario


def _parse_value(text: str) -> Any:
    value = _VALUES_READ.get(text)
    if value is not None:
        return value
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text  # a bare word such as lqr or my_pd:PD
    if type(value) in _SCALARS:  # an array or a table is the run's own: a later --set may edit it
        if len(_VALUES_READ) >= _VALUES_KEPT:
            _VALUES_READ.clear()
        _VALUES_READ[text] = value
    return value


# --set values already read (text -> number, string or boolean): a sweep's runs repeat them.
_VALUES_READ: dict[str, Any] = {}
_VALUES_KEPT = 65536


def overlay_assignments(path: str | Path) -> list[str]:
    """The ``KEY=VALUE`` assignments of an overlay file (``--set-file``): a TOML file of
    scenario tables (e.g. ``[controller.pid]`` gains written by ``segway-mj tune``), applied
    like as many ``--set``. Arrays of tables (``[[disturbance]]``) are not overlays."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ScenarioError(source, "file", f"cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ScenarioError(source, "file", "is not UTF-8 text") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "file", f"is not valid TOML ({exc})") from None
    out: list[str] = []

    def walk(node: dict[str, Any], prefix: str) -> None:
        for key, value in node.items():
            dotted = f"{prefix}{key}"
            if isinstance(value, dict):
                walk(value, dotted + ".")
            elif isinstance(value, list) and any(isinstance(v, dict) for v in value):
                raise ScenarioError(source, dotted, "an overlay holds tables of values, not arrays")
            else:
                out.append(f"{dotted}={_toml_value(value)}")

    walk(raw, "")
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def apply_set(raw: dict[str, Any], assignment: str) -> None:
    """Apply one ``--set KEY=VALUE`` (dotted key, TOML value) to the raw scenario dict."""
    key, sep, value = assignment.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError("--set", assignment, "expected KEY=VALUE, e.g. plant.m=40")
    parts = key.split(".")
    if not all(parts):
        raise ScenarioError("--set", key, "empty part in the dotted key")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(
                    "--set", key, f"{'.'.join(parts[:i])} has no entry {part} (add it in the file)"
                )
            node = node[int(part)]
        else:
            if part == "disturbance" and part not in node:
                raise ScenarioError(
                    "--set", key, "the scenario has no [[disturbance]] (add one in the file)"
                )
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, (dict, list)):
                raise ScenarioError("--set", key, f"{'.'.join(parts[: i + 1])} is not a table")
            node = nxt
    if isinstance(node, list):
        raise ScenarioError("--set", key, "cannot replace a whole array entry")
    node[parts[-1]] = _parse_value(value.strip())


def load_over(
    raw: dict[str, Any],
    source: str,
    text: str,
    overrides: list[str] | tuple[str, ...] = (),
    *,
    controller: str | None = None,
) -> Scenario:
    """:func:`load_raw` that leaves ``raw`` as it is (a base read once, made with each run's
    overrides): only the tables the overrides reach are copied, not the whole file."""
    return load_raw(
        _copied_along(raw, overrides, controller is not None),
        source,
        text,
        overrides,
        controller=controller,
    )


def _copied_along(
    raw: dict[str, Any], overrides: list[str] | tuple[str, ...], controller: bool
) -> dict[str, Any]:
    """``raw`` with every table and array on the path of an override (and ``controller``
    when ``--controller`` sets its type) copied: what :func:`apply_set` changes is a copy,
    the rest is shared (parsing reads it, never changes it)."""
    top = dict(raw)
    copied = {id(top)}
    paths = [a.partition("=")[0].strip().split(".")[:-1] for a in overrides]
    if controller:
        paths.append(["controller"])
    for parts in paths:
        node: Any = top
        for part in parts:
            at: str | int = part
            if isinstance(node, dict):
                child = node.get(part)
            elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
                at = int(part)
                child = node[at]
            else:
                break
            if not isinstance(child, (dict, list)):
                break  # apply_set makes a new table or names the error
            if id(child) not in copied:
                child = type(child)(child)
                copied.add(id(child))
                node[at] = child
            node = child
    return top


def load_raw(
    raw: dict[str, Any],
    source: str,
    text: str,
    overrides: list[str] | tuple[str, ...] = (),
    *,
    controller: str | None = None,
) -> Scenario:
    """:func:`load` of a file already read (``raw`` its parsed table, changed in place)."""
    for assignment in overrides:
        apply_set(raw, assignment)
    if controller is not None:
        raw.setdefault("controller", {})
        if not isinstance(raw["controller"], dict):
            raise ScenarioError(source, "controller", "must be a table")
        raw["controller"]["type"] = controller
    try:
        return _parse(raw, source, text)
    except ScenarioError as exc:
        if controller is not None and exc.key == "controller.type":
            raise ScenarioError("--controller", controller, exc.rule) from None
        if any(a.split("=")[0].strip() == exc.key for a in overrides):
            raise ScenarioError("--set", exc.key, exc.rule) from None
        if overrides:  # the file's value may be fine on its own: say what it was combined with
            raise ScenarioError(
                exc.source, exc.key, f"{exc.rule} (with --set {' '.join(overrides)})", exc.line
            ) from None
        raise
