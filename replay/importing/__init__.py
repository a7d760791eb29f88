"""Import recordings from other tools into this project's log format.

Sources: ROS 1 bags, ROS 2 bags (sqlite3 or MCAP storage, a directory or a single file),
and TUM RGB-D dataset folders.  The result is a log like a recorded one (colour, depth,
camera info, optionally the true pose), so every replay command runs on it unchanged.
"""

from replay.importing.core import ImportError_, ImportResult, import_source

__all__ = ["ImportError_", "ImportResult", "import_source"]
