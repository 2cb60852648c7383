"""Crash faults: re-designing a network for its surviving members (issue 6, ROS-free part).

When sensors of the network in force die, the robot announces the surviving member set (and a
new reporting sensor if the old one died); every survivor re-designs the same network for that
set with :func:`survivor_network` (a deterministic computation, so all of them get bit-identical
gains), and the interrupted steps are redone from the survivors' estimates at the first step
not all of them had completed (:class:`Fault`), with consensus over the surviving graph. The
certified bound chain restarts from the bounds of that step, as at a switch of network within
the task (:meth:`dsn_core.bounds.TightBounds.reconfigure`).

Rules (documented choices):

* the surviving graph is the subgraph induced by the survivors (edges among them);
* ``alpha = 2 / (lambda_2 + lambda_max)`` of the surviving graph (the original ``alpha`` may lie
  outside ``(0, 2 / lambda_max)`` of the new graph), ``L`` unchanged;
* observer gains are placed on the network's requested poles (for a network given by explicit
  gains, on the poles those gains achieved);
* the reporting sensor stays if it survived, otherwise the lowest surviving id reports.

Designs are memoized per scenario object. The first design in a process imports scipy's pole
placement (~0.6 s on this machine), which a node must not spend between detecting a fault and
acting on it, so :func:`predesign` computes every single-sensor failure once (scripts/launch.sh
does it with the scenario cache) and :func:`install` hands the results to a node process.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsn_core.errors import ReconfigurationError, ScenarioError
from dsn_core.scenario import build_network, Network, Scenario


@dataclass(frozen=True)
class Fault:
    """Sensor ``sensor`` is found dead while the robot waits for ``x_hat_s(t)`` (``t >= 1``),
    and the survivors redo the sensors' steps from ``redo`` on
    (:func:`dsn_core.simulate.simulate`).

    ``redo`` is the first step that not every survivor had completed when they were halted
    (the distributed system asks them), clamped to ``[t_start, t - 1]`` (``t_start``: the
    step the task in force began): normally ``t - 1``, the step the robot's report was being
    computed in, but a survivor that needed a value the dead sensor never sent is stuck
    earlier. ``None`` means ``max(t - 1, 1)``. The robot's decisions before ``t`` stand (their
    controls were applied); the bound chain restarts from the bounds of step ``redo``. This is
    what the distributed system observes and records (``summary.json``: ``faults``).
    """

    t: int
    sensor: int
    redo: int | None = None
    #: Which of the robot's recoveries found it (``summary.json``; faults of one recovery are
    #: one reconfiguration). 0: group by ``(t, redo)`` alone.
    recovery: int = 0

    @property
    def redo_step(self) -> int:
        """The first step the survivors redo (``t`` itself at ``t = 1``: nothing to redo)."""
        return self.redo if self.redo is not None else max(self.t - 1, 1)

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> Fault:
        """The fault of one entry of a run's ``summary.json`` ``faults`` (``t``, ``sensor``,
        ``recovery``, and ``redo`` once the robot decided it)."""
        return cls(t=int(record['t']), sensor=int(record['sensor']),
                   redo=None if record.get('redo') is None else int(record['redo']),
                   recovery=int(record.get('recovery', 0)))


#: (id of the scenario, network name, dead members) -> the survivor network or the refusal.
_MEMO: dict[tuple[int, str, tuple[int, ...]], Network | str] = {}


def survivor_network(scenario: Scenario, network: Network, dead: Collection[int]) -> Network:
    """``network`` re-designed for its members not in ``dead``.

    Raises
    ------
    ReconfigurationError
        When nobody survives, the survivors are not connected, or they are not collectively
        detectable (the reason is in the message).
    """
    dead_set = set(dead)
    gone = sorted(dead_set & set(network.members))
    if not gone:
        return network
    key = (id(scenario), network.name, tuple(gone))
    hit = _MEMO.get(key)
    if hit is None:
        try:
            hit = _design(scenario, network, dead_set, gone)
        except ReconfigurationError as exc:
            hit = str(exc)
        _MEMO[key] = hit
    if isinstance(hit, str):
        raise ReconfigurationError(hit)
    return hit


def network_in_force(scenario: Scenario, eta: int, faults: Iterable[Fault], t: int) -> Network:
    """The network whose consensus ran in step ``t`` of task ``eta`` (what its receipt masks
    are over): the task's network re-designed for the sensors found dead whose redo step is
    ``t`` or earlier (the survivors computed step ``t`` again without them).

    Raises
    ------
    ReconfigurationError
        When those survivors could not go on (the mission stopped: no step ``t`` was computed
        over them).
    """
    dead = {f.sensor for f in faults if f.redo_step <= t}
    return survivor_network(scenario, scenario.task(eta).network, dead)


def predesign(scenario: Scenario) -> dict[tuple[str, tuple[int, ...]], Network | str]:
    """Every task network re-designed for each single-sensor failure (or the reason it cannot
    go on), keyed by ``(network name, (dead sensor,))``."""
    out: dict[tuple[str, tuple[int, ...]], Network | str] = {}
    for task in scenario.tasks:
        net = task.network
        for i in net.members:
            try:
                out[(net.name, (i,))] = survivor_network(scenario, net, {i})
            except ReconfigurationError as exc:
                out[(net.name, (i,))] = str(exc)
    return out


def install(scenario: Scenario, designs: dict[tuple[str, tuple[int, ...]], Network | str]) -> None:
    """Make :func:`survivor_network` answer from ``designs`` (of :func:`predesign`) for
    ``scenario``."""
    for (name, gone), net in designs.items():
        _MEMO[(id(scenario), name, gone)] = net


def _design(scenario: Scenario, network: Network, dead_set: set[int], gone: list[int]) -> Network:
    members = tuple(i for i in network.members if i not in dead_set)
    if not members:
        msg = f'network {network.name}: every member is dead ({gone})'
        raise ReconfigurationError(msg)
    edges = tuple(e for e in network.edges if e[0] in members and e[1] in members)
    reporting = network.reporting if network.reporting in members else members[0]
    poles = network.observer_poles_requested
    if poles is None:
        poles = tuple(float(p) for p in np.sort(network.observer_poles_achieved.real))
    name = f"{network.name}-without-{'-'.join(str(i) for i in gone)}"
    try:
        return build_network(name=name, members=members, edges=edges, reporting=reporting,
                             L=network.L, alpha=None, A=scenario.A, sensors=scenario.sensors,
                             poles=poles, where=name)
    except ScenarioError as exc:
        msg = (f'network {network.name} cannot go on without sensor(s) {gone}: '
               f'{exc.problem}')
        raise ReconfigurationError(msg) from None
