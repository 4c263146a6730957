"""Typed errors of hubbeam_ros that a user can catch.

Every error raised on purpose by the package derives from :class:`HubbeamError`.
Where a standard exception fits as well (a missing file, a wrong type), the
error derives from it too, so ``except FileNotFoundError`` keeps working.
"""

from __future__ import annotations

__all__ = [
    "HubbeamError",
    "InterfaceError",
    "MsgDefsNotFoundError",
    "BagError",
    "BagNotFoundError",
    "NotABagError",
    "BagExistsError",
    "BagWriteError",
    "TopicNotFoundError",
    "TopicTypeError",
    "EmptyTopicError",
    "MessageDecodeError",
    "RigConfigError",
    "BagDamagedError",
]


class HubbeamError(Exception):
    """Base of every error raised on purpose by hubbeam_ros."""


# -- interfaces (messages and the typestore) ------------------------------------
class InterfaceError(HubbeamError):
    """A message definition cannot be loaded, parsed or registered."""


class MsgDefsNotFoundError(InterfaceError, FileNotFoundError):
    """The ``msg_defs/`` directory (the hubbeam_msgs definitions) was not found."""


# -- bags -------------------------------------------------------------------
class BagError(HubbeamError):
    """A bag cannot be read or written."""


class BagNotFoundError(BagError, FileNotFoundError):
    """The bag path does not exist."""


class NotABagError(BagError):
    """The path exists but is not a readable rosbag2 directory."""


class BagExistsError(BagError, FileExistsError):
    """The output bag directory exists and is not empty (pass ``overwrite=True``)."""


class BagWriteError(BagError):
    """A write was refused: unknown topic, wrong message type, closed bag."""


class TopicNotFoundError(BagError, LookupError):
    """A requested topic is not in the bag."""


class TopicTypeError(BagError, TypeError):
    """A topic in the bag has another message type than the one expected."""


class EmptyTopicError(BagError):
    """A requested topic is in the bag but holds no message."""


class MessageDecodeError(BagError):
    """A recorded message cannot be deserialized with its topic's message type."""


class BagDamagedError(NotABagError):
    """The bag's storage is damaged (a bad chunk, a cut file, a recording killed
    mid-write) so badly that no message could be read. ``damage`` lists each
    damaged region as ``(file, offset, what)``."""

    def __init__(self, message: str, damage: tuple[tuple[str, int, str], ...] = ()) -> None:
        super().__init__(message)
        self.damage = tuple(damage)


# -- rig configuration ---------------------------------------------------------
class RigConfigError(HubbeamError, ValueError):
    """The rig configuration (``config/rig.yaml``) is missing, malformed or has a
    value of the wrong type or out of range. ``problems`` lists every bad key as
    ``(key, value, what is allowed)``; nothing of the configuration is applied."""

    def __init__(self, message: str, problems: tuple[tuple[str, object, str], ...] = ()) -> None:
        super().__init__(message)
        self.problems = tuple(problems)
