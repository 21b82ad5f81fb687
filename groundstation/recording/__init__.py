"""MCAP recording, reading and replay.

``McapRecorder`` writes; ``read_log`` reads back (also logs whose writer was killed);
``foxglove`` builds Foxglove's well-known messages; ``topics`` names every channel we write.
"""

from .mcap_writer import McapRecorder
from .reader import LogContents, LogMessage, read_log

__all__ = ["LogContents", "LogMessage", "McapRecorder", "read_log"]
