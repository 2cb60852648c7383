"""How a collector puts a run's rows together from its messages (the live recorder and
``dsn-nav replay analyze`` share this, so both build the same trajectory).

Row ``t`` is complete when the diagnostics, the ground truth and the control of ``t`` are in
and every member of the network in force at the decision (``TriggerStatus.members``, or the
task's own network) has sent ``x_hat_i(t)`` *of the configuration generation in force*
(``TriggerStatus.gen``): after a crash reconfiguration the survivors send the steps they redo
again, computed by the re-designed network; those values belong to the rows decided after it.

Estimates that never come (*lost*; NaN in the trajectory, left out of ``est_error``, listed in
the summary as ``estimates_lost``): when the robot, waiting for ``x_hat(T)``, finds a sensor
dead, it halts the members of the network in force and asks each for the first step it has not
completed (:class:`~dsn_msgs_py.messages.Progress`; the ``go`` or ``stop`` announcement
carries the answers). For the rows ``t < T`` of the generation in force then,

* a survivor that had not completed step ``t - 1`` (stuck on a value the dead sensor never
  sent) never sends ``x_hat(t)`` of that generation;
* a dead sensor may have died before sending ``x_hat(t)`` for ``t >=`` the earliest answer
  (its neighbours could still finish the step before), or for ``t >= T - 1`` when nobody was
  asked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsn_core.scenario import Scenario
from dsn_core.simulate import Recorder
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import Control, Estimate, ReconfigMessage, TriggerStatus

#: ``x_hat_i(t)`` by step, then sensor, then configuration generation.
EstimateStore = dict[int, dict[int, dict[int, np.ndarray]]]


def keep_estimate(store: EstimateStore, e: Estimate) -> None:
    """Keep ``e`` (by step, sender and generation).

    Raises
    ------
    DecodeError
        ``duplicate`` for a second copy of the same generation.
    """
    have = store.setdefault(e.t, {}).setdefault(e.sender, {})
    if e.gen in have:
        raise DecodeError('estimate', f'step {e.t} (generation {e.gen}) from sensor '
                          f'{e.sender} already received', code='duplicate')
    have[e.gen] = e.xhat


@dataclass(frozen=True)
class Recovery:
    """What a crash recovery says about the estimates of the rows before it (see above)."""

    t: int
    gen: int
    dead: frozenset[int]
    progress: dict[int, int]

    def may_be_lost(self, d: TriggerStatus, sensor: int) -> bool:
        """Whether ``x_hat_sensor(d.t)`` of row ``d`` may never come because of this one."""
        if d.t >= self.t or d.gen != self.gen:
            return False
        if sensor in self.dead:
            first = min(self.progress.values()) if self.progress else self.t - 1
            return d.t >= first
        done = self.progress.get(sensor)
        return done is not None and d.t > done


def members(sc: Scenario, d: TriggerStatus) -> tuple[int, ...]:
    """The members of the network in force at the decision ``d``."""
    return d.members or sc.task(d.eta).network.members


def row_estimates(sc: Scenario, d: TriggerStatus, store: EstimateStore,
                  recoveries: list[Recovery] | None = None) -> dict[int, np.ndarray] | None:
    """The row's ``{i: x_hat_i(t)}`` of the generation in force, None while incomplete
    (estimates that may be lost, see above, are not waited for)."""
    have = store.get(d.t, {})
    out = {}
    for i in members(sc, d):
        got = have.get(i, {}).get(d.gen)
        if got is None:
            if recoveries and any(r.may_be_lost(d, i) for r in recoveries):
                continue
            return None
        out[i] = got
    return out


def lost_estimates(sc: Scenario, d: TriggerStatus, est: dict[int, np.ndarray]) -> list[int]:
    """Members of row ``d`` whose estimate is missing from ``est`` (lost, see above)."""
    return [i for i in members(sc, d) if i not in est]


@dataclass
class Collected:
    """What a collector has received of a run, by step (the live recorder's dictionaries, or
    what ``replay analyze`` read from a bag), and the rows it makes."""

    truth: dict[int, np.ndarray] = field(default_factory=dict)
    controls: dict[int, Control] = field(default_factory=dict)
    diags: dict[int, TriggerStatus] = field(default_factory=dict)
    estimates: EstimateStore = field(default_factory=dict)
    #: The robot's crash recoveries that were decided (``go`` / ``stop``).
    recoveries: list[Recovery] = field(default_factory=list)
    #: Every fault in the order found: ``{'t', 'sensor', 'recovery'}`` (+ ``'redo'`` once
    #: decided), the ``summary.json`` ``faults`` (the recorder adds the wall time).
    faults: list[dict[str, Any]] = field(default_factory=list)
    _halt_gen: dict[int, int] = field(default_factory=dict)
    #: Each ``go``: (generation after it, the step T waited for, every sensor dead then).
    _gos: list[tuple[int, int, frozenset[int]]] = field(default_factory=list)

    def dead_in(self, t: int, gen: int) -> frozenset[int]:
        """The sensors dead for step ``t`` in configuration generation ``gen`` (what the
        receipt pattern re-designs each attempt's network for): those the ``go`` that made
        ``gen`` announced, and those a later ``go`` of the same generation announced (dead
        outside the network in force, found while waiting for ``x_hat(T)``, ``T <= t + 1``).
        A fault that stopped the mission changed no configuration."""
        dead: frozenset[int] = frozenset()
        extra: set[int] = set()
        made = 0
        for g, found, announced in self._gos:
            if g > gen:
                break
            if g != made:
                dead, made = announced, g
            elif g == gen and found <= t + 1:
                extra |= announced
        return dead | extra

    def note_reconfig(self, rc: ReconfigMessage) -> list[dict[str, Any]]:
        """Take one of the robot's ``reconfig`` messages; return the faults it adds."""
        known = {f['sensor'] for f in self.faults}
        new = [{'t': rc.t, 'sensor': i, 'recovery': rc.seq} for i in rc.dead if i not in known]
        self.faults += new
        if rc.phase == 'halt':
            self._halt_gen.setdefault(rc.seq, rc.gen)
            return new
        gen = self._halt_gen.get(rc.seq, rc.gen)
        # This recovery's faults: found in it, or in a halt it restarted (same step, undecided).
        mine = [f for f in self.faults
                if f['recovery'] == rc.seq or (f['t'] == rc.t and 'redo' not in f)]
        for f in mine:
            f['recovery'] = rc.seq
            if rc.phase == 'go':
                f['redo'] = rc.redo
        if rc.phase == 'go':
            self._gos.append((rc.gen, rc.t, frozenset(rc.dead)))
        self.recoveries.append(Recovery(t=rc.t, gen=gen, dead=frozenset(rc.dead),
                                        progress=dict(rc.progress)))
        return new

    def row_complete(self, sc: Scenario, t: int) -> bool:
        """Whether every part of row ``t`` is in."""
        d = self.diags.get(t)
        if d is None or t not in self.truth or t not in self.controls:
            return False
        return row_estimates(sc, d, self.estimates, self.recoveries) is not None

    def step_states(self, sc: Scenario, t: int,
                    ) -> tuple[np.ndarray, dict[int, np.ndarray]] | None:
        """``x(t)`` and the members' ``{i: x_hat_i(t)}`` at the start of step ``t``, the states
        the simulator checks there (:func:`dsn_core.simulate.non_finite`); None while a part
        is missing. The members are those of row ``t``'s decision or, while that is missing
        (a decision whose terms overflowed is refused on the wire), those of the network the
        decision at ``t - 1`` handed the run to (fault-free runs only: with faults, the
        members in force are the decision's own)."""
        x = self.truth.get(t)
        if x is None:
            return None
        d = self.diags.get(t)
        if d is not None:
            est = row_estimates(sc, d, self.estimates, self.recoveries)
            return None if est is None else (x, est)
        prev = self.diags.get(t - 1)
        if self.faults or (t > 1 and prev is None):
            return None
        eta, gen = (prev.eta_next, prev.gen) if prev is not None else (1, 0)
        have = self.estimates.get(t, {})
        out = {}
        for i in sc.task(eta).network.members:
            got = have.get(i, {}).get(gen)
            if got is None:
                return None
            out[i] = got
        return x, out

    def complete_rows(self, sc: Scenario) -> int:
        """Length of the longest prefix ``t = 1..k`` of complete rows."""
        k = 0
        while self.row_complete(sc, k + 1):
            k += 1
        return k

    def assemble(self, sc: Scenario, rows: int,
                 ) -> tuple[Recorder, list[int], list[dict[str, int]]]:
        """Rows ``1..rows`` (complete) in a :class:`~dsn_core.simulate.Recorder`, the switching
        times among them, and the lost estimates (``{'t', 'sensor'}``)."""
        rec = Recorder(sc)
        switches: list[int] = []
        lost: list[dict[str, int]] = []
        for t in range(1, rows + 1):
            d = self.diags[t]
            est = row_estimates(sc, d, self.estimates, self.recoveries)
            assert est is not None
            lost += [{'t': t, 'sensor': i} for i in lost_estimates(sc, d, est)]
            rec.add_row(t, self.truth[t], est, self.controls[t].u, d.eta, d.f, d.h_e, d.h_c,
                        d.g_e, d.g_c, d.hbar_e, d.hbar_c, d.r, d.dwell,
                        members=members(sc, d))
            if d.eta_next != d.eta or d.mission_complete:
                switches.append(t)
        return rec, switches, lost
