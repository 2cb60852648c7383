"""The robot side: Algorithm 1, the event-triggered task-switching controller (SPEC section 3).

:class:`TaskSwitchController` is what the robot node runs: at each step ``t`` it takes the
reporting sensor's estimate ``x_hat_s(t)``, evaluates the trigger ``f(t) <= R_eta`` with the
bounds of the chosen mode, counts the dwell, decides a switch (returning the hand-over message
``M_{eta+1}``) and computes ``u(t) = K (x_hat_s(t) - r(t)) + u_r(t)``.
"""

from __future__ import annotations

from collections.abc import Collection
import dataclasses
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from dsn_core.bounds import (
    BOUND_MODES,
    Bounds,
    DEFAULT_WINDOW,
    make_tracker,
    SwitchInfo,
    TightBounds,
)
from dsn_core.errors import DsnCoreError, ReconfigurationError
from dsn_core.estimator import feedback_control, HandOver, Reconfiguration
from dsn_core.faults import survivor_network
from dsn_core.loss import check_masks, lost_any, MaskArray, step_matrices
from dsn_core.scenario import Network, Scenario

Array = NDArray[np.float64]


def vector_norm(v: Array) -> float:
    """``float(np.linalg.norm(v))`` of a 1-D float vector with the same bits: numpy computes
    it as ``sqrt(v . v)`` too, here without its argument dispatch (a third of the cost; the
    robot evaluates two every step)."""
    return math.sqrt(v.dot(v))


#: The bounds of a deferred decision (:meth:`TaskSwitchController.step` ``defer=True``) until
#: :meth:`TaskSwitchController.complete` fills them in: zeros, so ``f = min(g_e, g_c)``, which
#: is above the radius whenever a decision is deferred (never a hit).
DEFERRED = Bounds(h_e=0.0, h_c=0.0, hbar_e=0.0, hbar_c=0.0, e_s=0.0)


def trigger_value(h_e: float, g_e: float, h_c: float, g_c: float) -> float:
    """``f = min(h_e + g_e, h_c + g_c)``; ``f <= R`` proves ``x`` is in the target set."""
    return min(h_e + g_e, h_c + g_c)


def update_dwell(count: int, hit: bool, mode: str) -> int:
    """Dwell counter after one step: ``consecutive`` resets on a miss, ``cumulative`` keeps."""
    if hit:
        return count + 1
    return 0 if mode == 'consecutive' else count


@dataclass(frozen=True)
class Decision:
    """Everything the robot decided at step ``t``.

    ``eta`` is the task whose trigger was evaluated (in force at the start of ``t``);
    ``eta_next`` the task in force for the rest of the step (``!= eta`` after a switch).
    ``r_eval`` is the reference of ``eta`` at ``t`` (the one the bounds refer to) and
    ``dwell_count`` the count after this step's evaluation. ``mission_complete`` is set
    when task ``d`` was accomplished at ``t`` (the run ends; ``u`` is not applied).
    """

    t: int
    eta: int
    eta_next: int
    m: int
    u: Array
    f: float
    g_e: float
    g_c: float
    bounds: Bounds
    r_eval: Array
    dwell_count: int
    hit: bool
    handover: HandOver | None
    mission_complete: bool
    members: tuple[int, ...] = ()


#: Why a reconfiguration under loss is refused when the bounds at its redo step are not
#: certified (:meth:`TaskSwitchController.reconfigure`; the mission stops with it).
UNCERTIFIED_RESTART = ('the bounds at the redo step are not certified (the receipt masks of an '
                       'earlier step are missing): the survivors could never be certified')


class TaskSwitchController:
    """Algorithm 1 with a bound mode (``tight``, ``paper`` or ``oracle``).

    ``lossy=True``: consensus rounds may miss values, so the robot needs the receipt masks of
    every sensors' step (:meth:`receive_masks`); the tight bound then follows the realised
    pattern (SPEC 5.6, window ``window`` steps) and a step whose earlier masks are not all
    known has no certificate (its bounds are ``inf``: it never counts as inside the target).
    """

    def __init__(self, scenario: Scenario, *, bounds: str = 'tight', lossy: bool = False,
                 window: int = DEFAULT_WINDOW) -> None:
        if bounds not in BOUND_MODES:
            msg = f'bounds must be one of {list(BOUND_MODES)}, got {bounds!r}'
            raise DsnCoreError(msg)
        self.scenario = scenario
        self.mode = bounds
        self.lossy = lossy
        self.tracker = make_tracker(scenario, bounds, lossy=lossy, window=window)
        self.eta = 1
        self.t_start = 1
        self.count = 0
        self.done = False
        self.switch_times: list[int] = []
        #: The network in force (the task's, or its re-design for the survivors) and the
        #: sensors known to be dead.
        self.network: Network = scenario.task(1).network
        self.dead: set[int] = set()
        #: The estimate each decision of the task in force used, as far as a reconfiguration
        #: needs it: step -> (the reporting sensor, the bound on its error from the chain the
        #: decision was made under); filled at a reconfiguration for the decisions since the
        #: last one (``_chain_from``: the first step decided under the chain in force).
        self._used: dict[int, tuple[int, float]] = {}
        self._chain_from = 1

    def reconfigure(self, t: int, dead: Collection[int], *,
                    redo: int | None = None) -> Reconfiguration | None:
        """Sensors ``dead`` were found dead while the robot waits for ``x_hat_s(t)``.

        The sensors' steps from ``redo`` on (default ``t - 1``, the one computing ``x_hat(t)``)
        were interrupted (:class:`~dsn_core.faults.Fault`): if any of the dead belongs to the
        network in force, the network is re-designed for the survivors, the bound chain
        restarts from the bounds of step ``redo`` (as at a switch of network within the task),
        and the announcement for the survivors is returned: they redo the steps from ``redo``
        on from their ``x_hat(redo)`` (at ``t = 1`` they keep ``x_hat(1)``), and the new
        reporting sensor's ``x_hat(t)`` is what :meth:`step` must then be given. Dead sensors
        of a future network are remembered and left out at its switch.

        Raises
        ------
        ReconfigurationError
            When the survivors cannot carry on: the mission must stop with this reason.
        DsnCoreError
            When ``redo`` is not a step of the task in force before ``t``.
        """
        k = max(t - 1, 1) if redo is None else redo
        if not self.t_start <= k <= max(t - 1, 1):
            msg = (f'step {t}: redo step {k} is outside [{self.t_start}, {max(t - 1, 1)}] '
                   f'(the task in force began at step {self.t_start})')
            raise DsnCoreError(msg)
        new = set(dead) - self.dead
        self.dead |= new
        if not new & set(self.network.members):
            return None
        net = survivor_network(self.scenario, self.scenario.task(self.eta).network, self.dead)
        for j in range(max(k, self._chain_from), t):
            self._used[j] = (self.network.reporting, self.tracker.at(j - self.t_start).e_s)
        missing = [j for j in range(k, t) if j not in self._used]
        if missing:
            # Decided under a chain an earlier reconfiguration replaced, before its redo step.
            raise ReconfigurationError(
                f'the bounds at redo step {k} cannot be certified: the decision of step '
                f'{missing[0]} was made under a bound chain that a later reconfiguration '
                f'replaced from a later redo step')
        m = k - self.t_start
        now = self.tracker.at(m)
        if not math.isfinite(now.hbar_e) or not math.isfinite(now.hbar_c):
            # The chain would restart from no bound and stay uncertified (the trigger could
            # never fire again in this task): the masks of a step before the redo are missing,
            # in real time those a dead sensor never sent.
            raise ReconfigurationError(f'{UNCERTIFIED_RESTART} (redo step {k})')
        # The decisions of steps k .. t - 1 stand: their controls came from estimates the
        # survivors' redo does not reproduce (redone after k; at k another reporting sensor's),
        # which the restarted chain takes into account (TightBounds.reconfigure).
        decisions = []
        for j in range(k, t):
            s_used, e_used = self._used[j]
            kept = j == k and k >= self._chain_from and s_used == net.reporting
            handed = j == self.t_start and self.eta > 1     # every member holds the hand-over's
            if kept or handed:
                continue
            if not math.isfinite(e_used):
                raise ReconfigurationError(f'{UNCERTIFIED_RESTART} (redo step {k}: the decision '
                                           f'of step {j} had no certified estimate)')
            decisions.append((j - self.t_start, e_used))
        self.tracker.reconfigure(net, m, now, decisions)
        self.network = net
        self._chain_from = t
        return Reconfiguration(eta=self.eta, t=t, members=net.members, reporting=net.reporting,
                               redo=k)

    def receive_masks(self, t: int, masks: MaskArray | None) -> None:
        """The receipt masks ``(L, N)`` of the sensors' step ``t`` (over the network in force
        during it: the one after the decision of step ``t``); ``None``: still unknown.

        Masks of a step before the task in force began are of no use and ignored; masks may
        arrive late (a step is certified once every earlier one is known).
        """
        m = t - self.t_start
        if m < 0 or not isinstance(self.tracker, TightBounds):
            return
        if masks is None:
            self.tracker.record(m, None, lost=False)
            return
        check_masks(self.network, masks, t)
        self.tracker.record(m, step_matrices(self.network, masks),
                            lost=bool(lost_any(self.network, masks)))

    def step(self, t: int, xhat_s: Array, *, x_true: Array | None = None,
             defer: bool = False) -> Decision:
        """Run Algorithm 1 at step ``t`` (1-based) with the received ``x_hat_s(t)``.

        ``x_true`` is needed (and only used) by the ``oracle`` mode.

        ``defer=True`` (the real-time robot): when ``min(g_e, g_c) > R_eta`` the trigger cannot
        fire whatever the bounds (``f >= min(g_e, g_c)``: bounds are non-negative and rounding
        is monotone), so the bounds are not computed here; the decision (no hit, ``u``) is the
        same, and :meth:`complete` fills in ``bounds`` and ``f`` afterwards, bit for bit what
        ``defer=False`` gives. The control can go out first: under loss the realised-pattern
        recursion is most of the robot's work.
        """
        if self.done:
            raise DsnCoreError(f'step {t}: the mission is already complete')
        sc = self.scenario
        task = sc.task(self.eta)
        m = t - self.t_start
        r, u_r = task.reference.at(m)
        g_e = vector_norm(task.D @ xhat_s - task.center)
        g_c = vector_norm(task.D @ r - task.center)
        deferred = defer and self.mode != 'oracle' and min(g_e, g_c) > task.radius
        bd = DEFERRED if deferred else self.tracker.at(m)
        if self.mode == 'oracle':
            if x_true is None:
                raise DsnCoreError('the oracle bound mode needs the true state (simulation only)')
            f = vector_norm(task.D @ x_true - task.center)
        else:
            f = trigger_value(bd.h_e, g_e, bd.h_c, g_c)
        hit = f <= task.radius
        self.count = update_dwell(self.count, hit, sc.dwell_mode)
        count = self.count
        eta = self.eta
        handover: HandOver | None = None
        complete = False
        r_eval = r
        members_eval = self.network.members
        if self.count >= task.dwell:
            if self.eta == len(sc.tasks):
                self.switch_times.append(t)
                complete = True
                self.done = True
            else:
                new = sc.task(self.eta + 1)
                # May raise (the next network's survivors cannot start it, or the bound mode
                # cannot follow them): the decision of step t then never happened.
                net = survivor_network(sc, new.network, self.dead)
                recipients = tuple(sorted((set(self.network.members) | set(net.members))
                                          - self.dead))
                handover = HandOver(eta=self.eta + 1, t=t, xhat=np.array(xhat_s, dtype=float),
                                    reporting=net.reporting, recipients=recipients,
                                    members=None if net is new.network else net.members)
                r_new, u_new = new.reference.at(0)
                jump = float(np.linalg.norm(r_new - r))
                self.tracker.start_task(self.eta + 1, SwitchInfo(bd, jump), net)
                self.switch_times.append(t)
                self.network = net
                self.eta += 1
                self.t_start = t
                self._used = {}
                self._chain_from = t
                self.count = 0
                r, u_r = r_new, u_new
        u = feedback_control(sc.K, xhat_s, r, u_r)
        return Decision(t=t, eta=eta, eta_next=self.eta, m=m, u=u, f=f, g_e=g_e, g_c=g_c,
                        bounds=bd, r_eval=r_eval, dwell_count=count, hit=hit,
                        handover=handover, mission_complete=complete,
                        members=members_eval)


    def complete(self, dec: Decision) -> Decision:
        """``dec`` with the bounds and ``f`` that :meth:`step` ``(defer=True)`` left out (call it
        before the next step); a decision that has them is returned as it is."""
        if dec.bounds is not DEFERRED:
            return dec
        bd = self.tracker.at(dec.m)
        return dataclasses.replace(dec, bounds=bd,
                                   f=trigger_value(bd.h_e, dec.g_e, bd.h_c, dec.g_c))


def finite(x: float) -> float | None:
    """``x`` for JSON, ``None`` when not finite."""
    return x if math.isfinite(x) else None
