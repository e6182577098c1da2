"""What every table's reader shares: :class:`ScenarioError` (``file:line: key: rule``) and
:class:`_Reader`, which walks the raw TOML dict, converting and validating."""

from __future__ import annotations

import math
import re
from typing import Any

from segway_mj.errors import ParameterError

_DEG = math.pi / 180.0
# N·m and N: a thousand times the largest push or pitch torque a person or a kerb gives a
# Segway, and four orders below MuJoCo's mjMAXVAL (1e10), past which what the engine does with
# an applied wrench (blow up, reset the state, or drop it) depends on its release.
MAX_WRENCH = 1e6
# The TOML keys of a wrench: each is bounded by MAX_WRENCH in magnitude.
_WRENCH_KEYS = frozenset({"torque_nm", "fx_n", "fy_n", "fz_n"})
# A name becomes a file name (runs/NAME-CONTROLLER.mcap, runs/NAME.parquet): no '/', no '..'.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
# The types of a record's leaves and of a --set value kept as read.
_SCALARS = frozenset({float, int, str, bool, type(None)})


class ScenarioError(ValueError):
    """Bad scenario input; the message names the file, the key and the rule."""

    def __init__(self, source: str, key: str, rule: str, line: int | None = None) -> None:
        where = f"{source}:{line}" if line else source
        super().__init__(f"{where}: {key}: {rule}")
        self.source, self.key, self.rule, self.line = source, key, rule, line


def check_name(name: Any, source: str) -> str:
    """``name`` if it is a valid scenario or sweep name, else a :class:`ScenarioError`."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ScenarioError(
            source, "name", f"must be letters, digits, '-', '_' or '.', got {name!r}"
        )
    return name


class _Reader:
    """Walks the raw TOML dict, converting and validating, with errors that point home."""

    def __init__(self, source: str, text: str) -> None:
        self.source, self.text = source, text

    def fail(self, key: str, rule: str) -> ScenarioError:
        return ScenarioError(self.source, key, rule, self._line_of(key))

    def _line_of(self, key: str) -> int | None:
        """The line of ``key`` (dotted, array entries by index) in the file, if it is there."""
        if not self.text:
            return None
        parts = key.split(".")
        table, last = parts[:-1], parts[-1]
        if last.isdigit():
            table, last = parts, ""
        current: list[str] = []
        counts: dict[str, int] = {}
        for i, line in enumerate(self.text.splitlines(), 1):
            header = re.match(r"\s*(\[\[?)\s*([A-Za-z0-9_.-]+)\s*\]\]?", line)
            if header:
                name = header.group(2)
                if header.group(1) == "[[":
                    index = counts.get(name, 0)
                    counts[name] = index + 1
                    current = [*name.split("."), str(index)]
                else:
                    current = name.split(".")
                if not last and current == table:
                    return i
                continue
            if last and current == table and re.match(rf"\s*{re.escape(last)}\s*=", line):
                return i
        return None

    def table(self, raw: Any, key: str) -> dict[str, Any]:
        if raw is None:
            return {}
        if not isinstance(raw, dict):
            raise self.fail(key, f"must be a table, got {type(raw).__name__}")
        return raw

    def known(self, raw: dict[str, Any], prefix: str, allowed: tuple[str, ...] | Any) -> None:
        for k in raw:
            if k not in allowed:
                listed = ", ".join(sorted(allowed))
                raise self.fail(f"{prefix}{k}", f"unknown key (known: {listed})")

    def number(
        self,
        raw: dict[str, Any],
        key: str,
        prefix: str,
        default: float | None,
        *,
        positive: bool = False,
        nonneg: bool = False,
    ) -> float | None:
        if key not in raw:
            return default
        v = raw[key]
        full = f"{prefix}{key}"
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(full, f"must be a number, got {type(v).__name__} {v!r}")
        if isinstance(v, int) and not abs(v) < 1e300:  # beyond a float, or close to
            raise self.fail(full, f"must be a finite number within ±1e300, got {_short(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(full, f"must be finite, got {v!r}")
        if positive and not v > 0:
            raise self.fail(full, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise self.fail(full, f"must be >= 0, got {v!r}")
        if key in _WRENCH_KEYS and not abs(v) <= MAX_WRENCH:
            raise self.fail(
                full, f"must be within ±{MAX_WRENCH:.0e} (a physical bound on a wrench), got {v!r}"
            )
        return v

    def num(
        self, raw: dict[str, Any], key: str, prefix: str, default: float, **rules: bool
    ) -> float:
        """:meth:`number` with a default, so never ``None``."""
        value = self.number(raw, key, prefix, default, **rules)
        return default if value is None else value

    def string(self, raw: dict[str, Any], key: str, prefix: str, default: str) -> str:
        v = raw.get(key, default)
        if not isinstance(v, str):
            raise self.fail(f"{prefix}{key}", f"must be a string, got {type(v).__name__}")
        return v


def _integer(rd: _Reader, raw: dict[str, Any], key: str, prefix: str, hi: int) -> int:
    """A whole number in [0, ``hi``] (0 when absent)."""
    v = raw.get(key, 0)
    if isinstance(v, bool) or not isinstance(v, int):
        raise rd.fail(f"{prefix}{key}", f"must be a whole number, got {type(v).__name__} {v!r}")
    if not 0 <= v <= hi:
        raise rd.fail(f"{prefix}{key}", f"must be between 0 and {hi}, got {_short(v)}")
    return v


def _short(v: int) -> str:
    """An integer as a message shows it: in full up to 15 digits, else as ``1.23e+300``."""
    digits = str(abs(v))
    if len(digits) <= 15:
        return str(v)
    sign = "-" if v < 0 else ""
    return f"{sign}{digits[0]}.{digits[1:3]}e+{len(digits) - 1}"


# ---------------------------------------------------------------- a record's own rules
# (they raise ParameterError: the readers below name the TOML key)


def _finite(key: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(key, f"must be a finite number, got {value!r}")


def _positive(key: str, value: float) -> None:
    _finite(key, value)
    if not value > 0:
        raise ParameterError(key, f"must be > 0, got {value!r}")


def _non_negative(key: str, value: float) -> None:
    _finite(key, value)
    if value < 0:
        raise ParameterError(key, f"must be >= 0, got {value!r}")


def _window(key: str, t_start: float, t_end: float) -> None:
    _non_negative(f"{key}.t_start", t_start)
    _finite(f"{key}.t_end", t_end)
    if not t_end > t_start:
        raise ParameterError(f"{key}.t_end", f"must be > t_start = {t_start!r}, got {t_end!r}")


# ---------------------------------------------------------- tables of records ([world.*]), SI units


def _world_values(
    rd: _Reader,
    t: dict[str, Any],
    prefix: str,
    keys: dict[str, tuple[str, float]],
    required: tuple[str, ...],
    extra: tuple[str, ...] = (),
) -> dict[str, float]:
    """The numbers of one ``[world.*]`` table, in SI units, by field name."""
    rd.known(t, prefix, (*keys, *extra))
    for k in required:
        if k not in t:
            line = rd._line_of(prefix.rstrip("."))  # the table's line: the key is not there
            raise ScenarioError(
                rd.source, f"{prefix}{k}", f"is required ({', '.join(required)})", line
            )
    return {f: rd.num(t, k, prefix, 0.0) * scale for k, (f, scale) in keys.items() if k in t}


def _world_error(
    rd: _Reader, prefix: str, keys: dict[str, tuple[str, float]], exc: ParameterError
) -> ScenarioError:
    """A :mod:`segway_mj.scenario.world` record's ``ParameterError`` (``patch.x_max``) as the
    scenario's ``world.patch.0.x_max_m``."""
    name = exc.key.split(".", 1)[-1].split("[")[0]
    toml = next((k for k, (f, _) in keys.items() if f == name), None)
    if name == "force":
        toml = "fx_n"
    key = f"{prefix}{toml}" if toml else prefix.rstrip(".")
    return rd.fail(key, exc.rule)


def _world_tables(
    rd: _Reader, raw: Any, key: str, cls: Any, keys: dict[str, tuple[str, float]],
    required: tuple[str, ...], duration: float, time_key: str | None,
) -> tuple[Any, ...]:  # fmt: skip
    """An array of tables (``[[world.patch]]`` ...) as a tuple of ``cls`` records."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise rd.fail(key, f"must be an array of tables ([[{key}]])")
    out = []
    for i, entry in enumerate(raw):
        prefix = f"{key}.{i}."
        vals = _world_values(rd, rd.table(entry, f"{key}.{i}"), prefix, keys, required)
        if time_key is not None and not vals.get(keys[time_key][0], 0.0) < duration:
            raise rd.fail(f"{prefix}{time_key}", f"must be < duration_s = {duration!r}")
        if "force" in getattr(cls, "__dataclass_fields__", {}):  # Push
            force = (vals.pop("fx", 0.0), vals.pop("fy", 0.0), vals.pop("fz", 0.0))
            vals["force"] = force  # type: ignore[assignment]
        try:
            out.append(cls(**vals))
        except ParameterError as exc:
            raise _world_error(rd, prefix, keys, exc) from None
    return tuple(out)


def _world_table(
    rd: _Reader, raw: Any, key: str, cls: Any, keys: dict[str, tuple[str, float]],
    required: tuple[str, ...],
) -> Any:  # fmt: skip
    """A single ``[world.NAME]`` table as a ``cls`` record (None when absent)."""
    if raw is None:
        return None
    prefix = f"{key}."
    t = rd.table(raw, key)
    vals: dict[str, Any] = _world_values(
        rd, t, prefix, keys, required, ("seed",) if _seeded(cls) else ()
    )
    if _seeded(cls):
        vals["seed"] = _integer(rd, t, "seed", prefix, 2**32 - 1)
    try:
        return cls(**vals)
    except ParameterError as exc:
        raise _world_error(rd, prefix, keys, exc) from None


def _seeded(cls: Any) -> bool:
    """Whether records of ``cls`` are drawn from a ``seed`` (an integer key: ``Bumps``)."""
    return "seed" in getattr(cls, "__dataclass_fields__", {})
