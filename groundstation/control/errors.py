"""Errors of the control package (user-caused, so reported without a traceback)."""

from __future__ import annotations

from ..errors import UserError


class ControlError(UserError):
    """The NMPC cannot be set up or called as asked (bad settings, bad state, bad reference)."""

    exit_code = 9


class SolverUnavailableError(ControlError):
    """The requested solver backend cannot run on this machine (e.g. OpEn's Rust build)."""
