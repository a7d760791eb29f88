"""Errors of the log layer; each wraps the library error it caught (``raise ... from err``)."""

from __future__ import annotations

from replay.errors import VslamError


class LogError(VslamError):
    """A log cannot be read or written; the message names the file and the problem."""


class NotMcapError(LogError):
    """The file is empty, not a file, or does not start with the MCAP magic."""


class ProfileError(LogError):
    """The file is MCAP but not of the ``ros2`` profile with ``cdr`` messages."""


class MissingTopicsError(LogError):
    """The log lacks a topic the caller requires."""


class CorruptLogError(LogError):
    """A record fails its CRC, does not decompress or does not parse."""


class IncompleteLogWarning(UserWarning):
    """The log has no summary (an unfinished recording); it is read by a linear scan."""
