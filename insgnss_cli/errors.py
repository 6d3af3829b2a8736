"""Errors a user can cause. The CLI turns these into one line and exit status 2."""

from __future__ import annotations


class InputError(Exception):
    """Bad input file, bad configuration or empty data: the message names what and where."""

    def __init__(self, message: str, where: str | None = None) -> None:
        self.where, self.message = where, message
        super().__init__(f"{where}: {message}" if where else message)


class FilterDivergence(InputError):
    """The filter state or covariance became invalid: names the epoch and the state block (exit 3)."""
