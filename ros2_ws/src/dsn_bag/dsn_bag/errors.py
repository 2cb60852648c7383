"""Errors raised by dsn_bag."""

from __future__ import annotations


class BagError(Exception):
    """A bag cannot be written, read or replayed; the message says why (one line)."""


class VerifyError(BagError):
    """A recorded message differs from what the core computes from the recorded inputs."""
