"""Errors a user can act on. The CLI prints them as one short message and exits with code 2; never a traceback."""

from __future__ import annotations


class FlickctlError(Exception):
    """Bad input or an impossible request: names the file, the field path and the reason where they are known."""

    exit_code = 2

    def __init__(self, reason: str, *, file: str | None = None, field: str | None = None):
        self.reason = reason
        self.file = file
        self.field = field
        super().__init__(self.message)

    @property
    def message(self) -> str:
        parts = [p for p in (self.file, self.field) if p]
        return ": ".join([*parts, self.reason])


class ProfileError(FlickctlError):
    """A cell profile that cannot be read or does not validate."""


class PlanningError(FlickctlError):
    """A target the cell cannot reach (arm speed limit, bar, geometry)."""


class ModelUnavailable(FlickctlError):
    """The learned finger model (planner step 1) is missing or does not match the profile."""


class BackendError(FlickctlError):
    """A backend that cannot be connected or driven (missing extra, dead bus, simulator failure)."""
