"""The one-process system builder (it lives in dsn_system.inprocess; re-exported here)."""

from __future__ import annotations

from dsn_system.inprocess import params, System, system

__all__ = ['System', 'params', 'system']
