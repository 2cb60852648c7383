"""Errors raised by dsn_msgs_py."""

from __future__ import annotations

#: Reason classes of a rejected message (``DecodeError.code``), in the order reports list them.
#: Contract (decode): ``malformed`` (not the kind's CDR frame / layout), ``length``,
#: ``header`` (t, l, sender, epoch not integers in range), ``sender`` (not a configured
#: sender of that topic), ``non_finite``, ``content`` (a payload field out of its domain);
#: authentication: ``unauthenticated`` (no tag), ``bad_signature`` (a tag that does not verify);
#: protocol (the nodes): ``stale`` (a step/round already done), ``duplicate`` (a second copy of
#: a buffered or consumed message), ``future`` (further ahead than the protocol lets a writer
#: run), ``unexpected`` (well-formed but not what this step expects: wrong sender, epoch, round).
REASONS = ('malformed', 'length', 'header', 'sender', 'non_finite', 'content', 'unauthenticated',
           'bad_signature', 'stale', 'duplicate', 'future', 'unexpected')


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
    code
        The reason class, one of :data:`REASONS` (what rejections are counted by).
    """

    def __init__(self, kind: str, reason: str, *, code: str = 'content') -> None:
        self.kind = kind
        self.reason = reason
        self.code = code
        super().__init__(f'{kind}: {reason}')


class AuthError(DsnMsgsError, ValueError):
    """The authentication key file is missing, unreadable, too short or readable by others."""
