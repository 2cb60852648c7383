"""Errors raised by dsn_msgs_py."""

from __future__ import annotations


class DsnMsgsError(Exception):
    """Base class of every error raised on purpose by dsn_msgs_py."""


class DecodeError(DsnMsgsError, ValueError):
    """A received message does not follow the contract; ``reason`` says why.

    Parameters
    ----------
    kind
        The message kind being decoded (``measurement``, ``consensus``, ...).
    reason
        What is wrong, in words (length, a non-finite value, an unknown sender, ...).
    """

    def __init__(self, kind: str, reason: str) -> None:
        self.kind = kind
        self.reason = reason
        super().__init__(f'{kind}: {reason}')
