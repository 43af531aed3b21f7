"""Exception types raised by engage.

Every error a user can cause (a bad scenario file, a bad CLI value, a malformed trial log) is an
:class:`EngageError`; the command-line interface turns it into one line on standard error and exit
status 2. Messages name the field, the value, and what would be valid.

Example:
    >>> from engage.system.errors import ConfigError
    >>> try:
    ...     raise ConfigError("positions[0].bumps[0].peak = 1.2 must lie in [0, 1]")
    ... except ConfigError as err:
    ...     print(err)
    positions[0].bumps[0].peak = 1.2 must lie in [0, 1]
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "EngageError",
    "InputDataError",
    "LogFormatError",
    "ModelFittingError",
    "RequestError",
    "StateError",
    "StorageError",
    "StudyIntegrityError",
    "StudyIntegrityWarning",
    "StudyInterruptedError",
]


class EngageError(Exception):
    """Base class of every error engage raises on purpose."""


class ConfigError(EngageError, ValueError):
    """A scenario file, configuration value or command-line option is invalid."""


class InputDataError(EngageError, ValueError):
    """Training data for a surrogate is invalid: NaN or infinite, outside the domain, or not 0/1."""


class LogFormatError(EngageError, ValueError):
    """A trial log (Parquet or CSV) is missing, empty, or has an invalid row or column."""


class ModelFittingError(EngageError, RuntimeError):
    """Hyperparameter fitting failed; callers keep the previous hyperparameters."""


class StateError(EngageError, RuntimeError):
    """A robot's state folder is damaged, foreign, of a newer schema, or in use by another process.

    Nothing on disk is changed when it is raised.
    """


class StorageError(EngageError, OSError):
    """The operating system refused a write: a full disk, a file-size limit, no permission.

    The message names the path and the reason; the file that was to be replaced is unchanged.
    """


class StudyIntegrityError(EngageError):
    """A study folder's unit files do not match its manifest.

    A unit file that is truncated, altered, missing or not listed: loading refuses the folder;
    rerunning the study recomputes the damaged units.
    """


class StudyIntegrityWarning(UserWarning):
    """A study folder's unit file was damaged, missing or unrecorded, and is being recomputed.

    The command line prints it as one line ``engage: warning: ...``.
    """


class StudyInterruptedError(EngageError):
    """A study stopped by SIGINT or SIGTERM; every finished unit was kept.

    Args:
        message: What is done and how to resume.
        signal_number: The signal (``signal.SIGINT`` or ``signal.SIGTERM``); the command line
            exits with ``128 + signal_number`` (130 or 143).
    """

    def __init__(self, message: str, signal_number: int) -> None:
        super().__init__(message)
        self.signal_number = signal_number


class RequestError(EngageError, ValueError):
    """A request to a robot's learner is invalid; nothing was changed.

    Args:
        message: One line naming the field, the value and what would be valid.
        field: The request field at fault (``None`` when no single field is).
        status: The HTTP status the service answers with: 422 (an invalid value), 404 (an
            unknown decision id) or 409 (a conflict with an earlier request).
    """

    def __init__(self, message: str, field: str | None = None, status: int = 422) -> None:
        super().__init__(message)
        self.field = field
        self.status = status
