"""MCAP recording, the live view, reading and replay.

``McapRecorder`` writes; ``live.LiveView`` serves the same channels to Foxglove while a run goes;
``read_log`` reads back (also logs whose writer was killed); ``foxglove`` builds Foxglove's
well-known messages; ``run_log`` names and types every channel we write.
"""

from .mcap_writer import McapRecorder
from .reader import LogContents, LogMessage, read_log

__all__ = ["LogContents", "LogMessage", "McapRecorder", "read_log"]
