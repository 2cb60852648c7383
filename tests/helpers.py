"""Shared helpers of the test suite (scenario files and mutated copies)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from dsn_core.scenario import Scenario, scenario_from_dict

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / 'scenarios'
PAPER = SCENARIOS / 'paper.yaml'
MIXED = SCENARIOS / 'mixed.yaml'


def raw(path: Path = PAPER) -> dict[str, Any]:
    """The YAML of a shipped scenario as a dictionary (a fresh deep copy)."""
    return copy.deepcopy(yaml.safe_load(path.read_text(encoding='utf-8')))


def variant(path: Path = PAPER, **noise: str) -> Scenario:
    """A shipped scenario with the noise distributions replaced, e.g. ``process='corner'``."""
    d = raw(path)
    for key, dist in noise.items():
        d['noise'][key]['distribution'] = dist
    return scenario_from_dict(d, source=f'{path.name}+{noise}')
