"""Figures and the markdown report of a logged run (matplotlib, Agg; no Textual here).

``write_run_report(model, out_dir)`` draws the paper's Fig. 4-6 style figures plus tracking,
battery and NMPC plots from a :class:`~groundstation.recording.replay.ReplayModel`.
"""

from .report import ReportError, ReportResult, write_run_report

__all__ = ["ReportError", "ReportResult", "write_run_report"]
