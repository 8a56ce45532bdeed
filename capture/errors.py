"""The error tree of wirescan.

Every error a user can cause (a wrong path, a file that is not a flight log, a
missing topic ...) is a :class:`WirescanError`. The CLI turns it into one line
and a non-zero exit code; library code raises it with enough context for that
line to be useful on its own.
"""

from __future__ import annotations


class WirescanError(Exception):
    """Base of every error that is the user's input rather than a bug."""

    exit_code = 2


class FlightLogError(WirescanError):
    """A flight log cannot be read as one. ``path`` names the file."""

    def __init__(self, path: str, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = path
        self.detail = message


class LogNotFoundError(FlightLogError):
    """The path does not exist or is not a readable file."""


class NotMcapError(FlightLogError):
    """The file does not start with the MCAP magic bytes."""


class DamagedLogError(FlightLogError):
    """An MCAP file whose start (magic, header) is damaged: what identifies it is lost."""


class EmptyLogError(FlightLogError):
    """The file has zero bytes."""


class TruncatedHeaderError(FlightLogError):
    """The file ends before its MCAP header record is complete."""


class WrongFormatError(FlightLogError):
    """An MCAP file, but not a wirescan flight log (``flight.format``)."""


class UnsupportedVersionError(FlightLogError):
    """A wirescan flight log of a major version this reader does not know."""


class MissingTopicError(FlightLogError):
    """A topic the contract requires has no message in the file."""

    def __init__(self, path: str, topic: str, message: str) -> None:
        super().__init__(path, message)
        self.topic = topic


class UndecodableImageError(FlightLogError):
    """A photo's bytes do not decode as the image format it claims."""

    def __init__(self, path: str, seq: int, message: str) -> None:
        super().__init__(path, message)
        self.seq = seq


class DamagedMetadataError(FlightLogError):
    """A metadata record fails its checksum (or cannot be parsed): its values are not used.

    ``name`` is the record (``origin``, ``camera_mount`` ...).
    """

    def __init__(self, path: str, name: str, message: str) -> None:
        super().__init__(path, message)
        self.name = name


class UntrustworthyLogError(FlightLogError):
    """A log was read, but part of what it holds cannot be trusted (a photo that does
    not decode, damaged metadata). Raised by ``inspect`` after it printed its summary."""


class WriterError(WirescanError):
    """The flight-log writer cannot take or store a message."""


class WriterQueueFull(WriterError):
    """The writer's bounded queue is full: the item was not taken.

    Raised instead of blocking the caller; the writer counts every refused item
    and records the loss as a ``/capture/event`` once it has room again.
    """


class WriterClosed(WriterError):
    """The writer was closed (or failed) and takes no more messages."""
