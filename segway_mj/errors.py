"""The project's errors, in one light module: a parameter object's (it names the parameter, so
callers can point at it), a log's, a controller's, the viewer's. The command line catches
them without importing what raises them; :func:`shown`, how a number is written in them."""

from __future__ import annotations


def shown(value: float, decimals: int) -> str:
    """``value`` with ``decimals`` decimals while that stays short (|value| < 1e6), else with
    3 significant digits: a huge number in a message or a summary stays one short word
    (``1.23e+300``, not 300 digits)."""
    if abs(value) < 1e6 or value != value:
        return f"{value:.{decimals}f}"
    return f"{value:.3g}"


class RerunUnavailable(RuntimeError):
    """No viewer to stream to (no display to spawn one, nothing listening at the URL)."""


class ParameterError(ValueError):
    """``key`` broke ``rule``; the message is ``"key rule"``."""

    def __init__(self, key: str, rule: str) -> None:
        super().__init__(f"{key} {rule}")
        self.key, self.rule = key, rule


class LogError(ValueError):
    """An MCAP file that cannot be read as a segway-mj log."""


class ControllerError(RuntimeError):
    """A controller that raised or returned something that is not a finite torque."""

    log: object = None  # where the run's log was kept, when the caller knows
