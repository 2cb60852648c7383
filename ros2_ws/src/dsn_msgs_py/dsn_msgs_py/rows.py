"""How a collector puts a run's rows together from its messages (the live recorder and
``dsn-nav replay analyze`` share this, so both build the same trajectory).

Row ``t`` is complete when the diagnostics, the ground truth and the control of ``t`` are in
and every member of the network in force at the decision (``Diagnostics.members``, or the
task's own network) has sent ``x_hat_i(t)`` *of the configuration generation in force*
(``Diagnostics.gen``): after a crash reconfiguration the survivors send a step's estimate again,
computed by the re-designed network, and that one supersedes the first.

A sensor that is found dead while the robot waits for ``x_hat(T)`` may have been killed after
its last consensus value of step ``T - 2`` went out but before its ``x_hat(T - 1)`` did: its
neighbours could finish that step, the robot decided ``T - 1``, and the estimate never comes.
That one estimate is *lost*: the row is complete without it (NaN in the trajectory, not in
``est_error``) and the summary lists it (``estimates_lost``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dsn_core.scenario import Scenario
from dsn_core.simulate import Recorder
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import Control, Diagnostics, Estimate

#: ``x_hat_i(t)`` by step, then sensor: ``(gen, x_hat)``.
EstimateStore = dict[int, dict[int, tuple[int, np.ndarray]]]


def keep_estimate(store: EstimateStore, e: Estimate) -> None:
    """Keep ``e`` unless a copy of its generation or a later one is already in ``store``.

    Raises
    ------
    DecodeError
        ``duplicate`` for a second copy of the same generation (an older one is dropped
        silently: it was superseded by a reconfiguration).
    """
    have = store.setdefault(e.t, {})
    old = have.get(e.sender)
    if old is not None:
        if old[0] == e.gen:
            raise DecodeError('estimate', f'step {e.t} from sensor {e.sender} already '
                              'received', code='duplicate')
        if old[0] > e.gen:
            return
    have[e.sender] = (e.gen, e.xhat)


def members(sc: Scenario, d: Diagnostics) -> tuple[int, ...]:
    """The members of the network in force at the decision ``d``."""
    return d.members or sc.task(d.eta).network.members


def row_estimates(sc: Scenario, d: Diagnostics, store: EstimateStore,
                  dead: dict[int, int] | None = None) -> dict[int, np.ndarray] | None:
    """The row's ``{i: x_hat_i(t)}`` of the generation in force, None while incomplete.

    ``dead`` maps a sensor found dead to the step ``T`` whose report the robot was waiting
    for; its ``x_hat(T - 1)`` may be missing (lost, see above).
    """
    have = store.get(d.t, {})
    out = {}
    for i in members(sc, d):
        got = have.get(i)
        if got is None or got[0] != d.gen:
            if dead is not None and dead.get(i) == d.t + 1:
                continue
            return None
        out[i] = got[1]
    return out


def lost_estimates(sc: Scenario, d: Diagnostics, est: dict[int, np.ndarray]) -> list[int]:
    """Members of row ``d`` whose estimate is missing from ``est`` (lost, see above)."""
    return [i for i in members(sc, d) if i not in est]


@dataclass
class Collected:
    """What a collector has received of a run, by step (the live recorder's dictionaries, or
    what ``replay analyze`` read from a bag), and the rows it makes."""

    truth: dict[int, np.ndarray] = field(default_factory=dict)
    controls: dict[int, Control] = field(default_factory=dict)
    diags: dict[int, Diagnostics] = field(default_factory=dict)
    estimates: EstimateStore = field(default_factory=dict)
    #: Sensor -> the step ``T`` of its fault (see :func:`row_estimates`).
    dead: dict[int, int] = field(default_factory=dict)

    def row_complete(self, sc: Scenario, t: int) -> bool:
        """Whether every part of row ``t`` is in."""
        d = self.diags.get(t)
        if d is None or t not in self.truth or t not in self.controls:
            return False
        return row_estimates(sc, d, self.estimates, self.dead) is not None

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
            est = row_estimates(sc, d, self.estimates, self.dead)
            assert est is not None
            lost += [{'t': t, 'sensor': i} for i in lost_estimates(sc, d, est)]
            rec.add_row(t, self.truth[t], est, self.controls[t].u, d.eta, d.f, d.h_e, d.h_c,
                        d.g_e, d.g_c, d.hbar_e, d.hbar_c, d.r, d.dwell,
                        members=members(sc, d))
            if d.eta_next != d.eta or d.mission_complete:
                switches.append(t)
        return rec, switches, lost
