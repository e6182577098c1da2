"""The project's errors, in one light module: a parameter object's (it names the parameter, so
callers can point at it), a log's, a controller's, the viewer's. The command line catches
them without importing what raises them."""

from __future__ import annotations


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
