"""The one exception hierarchy of labrig.

Every error labrig raises on purpose derives from :class:`LabrigError`; the CLI turns
these into a one-line message and exit code 2 (bad usage or input) or 1 (runtime failure).
"""
from __future__ import annotations


class LabrigError(Exception):
    """Base of all labrig errors. ``exit_code`` is what the CLI exits with."""

    exit_code = 1


class UsageError(LabrigError, ValueError):
    """Bad option, bad config file, unknown coupler... (CLI exit code 2).

    Also a :class:`ValueError` (as pyserial's errors for bad arguments are), so that code written against
    the standard library's conventions catches it.
    """

    exit_code = 2


class ConfigError(UsageError):
    """A rig configuration (TOML) that cannot be used."""


class ProtocolError(LabrigError):
    """A frame or reply that violates the wire protocol."""


class DeviceError(LabrigError):
    """A device that does not answer, identifies wrongly or fails a health check."""


class DisconnectedError(DeviceError):
    """The serial port went away (unplugged, simulator closed its pty)."""


class SessionError(LabrigError):
    """A session file that cannot be written or read."""


class SessionFormatError(SessionError, UsageError):
    """A file that is not a (readable) labrig session."""

    exit_code = 2


class ImportFileError(UsageError):
    """A file that ``labrig import`` cannot turn into a session (the message names the file, the row or
    column, and what to do)."""


class DiskFullError(SessionError):
    """The disk filled up while recording."""


class ModelError(LabrigError):
    """A mechanism that cannot be assembled or a model that fails to converge."""


class AnalysisError(LabrigError):
    """An analysis that cannot be carried out on the given data."""
