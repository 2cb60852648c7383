"""The one-process system builder (it lives in dsn_plant_sim.inprocess; re-exported here)."""

from __future__ import annotations

from dsn_plant_sim.inprocess import params, System, system

__all__ = ['System', 'params', 'system']
