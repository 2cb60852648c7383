"""What a run with receipts records beyond its rows (the live recorder and ``dsn-nav replay``
share this): every member's receipt masks and late values by step, the plant's timing of each
step (real time), and from them the realised receipt pattern and the real-time summary.

The pattern (:meth:`RealTimeLog.pattern`) is what :func:`dsn_core.simulate.simulate` needs to
reproduce the run bit for bit: the masks of every step (from the members' estimates) and, for
the decisions the robot took without the previous step's masks, how far they were known
(``TriggerStatus.masks_through``).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsn_core.errors import ReconfigurationError
from dsn_core.faults import survivor_network
from dsn_core.loss import full_masks, RecordedReceipts
from dsn_core.scenario import Network, Scenario
from dsn_msgs_py.messages import Estimate, StepTiming, TriggerStatus

#: ``(step, configuration generation) -> the sensors dead then`` (:meth:`RealTimeLog.attempts`).
DeadIn = Callable[[int, int], Collection[int]]


def _popcount(x: int) -> int:
    return bin(int(x)).count('1')


def percentile(values: list[float], q: float) -> float | None:
    """The ``q``-th percentile (0..100, linear interpolation, numpy's default); None if
    empty."""
    return float(np.percentile(values, q)) if values else None


@dataclass
class RealTimeLog:
    """Receipts, late values and step timing of one run."""

    #: (consensus step t, sender, configuration generation) -> the masks of its L rounds
    #: (from ``x_hat(t + 1)``; a step redone after a fault has those of each attempt).
    receipts: dict[tuple[int, int, int], tuple[int, ...]] = field(default_factory=dict)
    #: (estimate step, sender) -> values that came after their round had closed.
    late: dict[tuple[int, int], int] = field(default_factory=dict)
    #: step -> the plant's timing of its release.
    timing: dict[int, StepTiming] = field(default_factory=dict)

    def keep_estimate(self, e: Estimate) -> None:
        """Note the receipts and late count an estimate carries (``x_hat(1)`` has none)."""
        if e.t >= 2 and e.receipts:
            self.receipts[(e.t - 1, e.sender, e.gen)] = tuple(int(m) for m in e.receipts)
        if e.late:
            self.late[(e.t, e.sender)] = int(e.late)

    def keep_timing(self, s: StepTiming) -> None:
        """Note the plant's timing of step ``s.t``."""
        self.timing[s.t] = s

    def attempts(self, sc: Scenario, diags: Mapping[int, TriggerStatus],
                 dead: DeadIn | None = None,
                 ) -> Iterator[tuple[int, Network, NDArray[np.uint64]]]:
        """``(t, network, masks)`` of every decided step's consensus whose members' masks are
        all in, per attempt, in step order and, within a step, by configuration generation
        (the last attempt last).

        ``dead(t, g)``: the sensors dead for step ``t`` in configuration generation ``g``
        (:meth:`~dsn_bag.rows.Collected.dead_in`; none without faults). Generation ``g``'s
        masks of step ``t`` are over ``eta_next``'s network re-designed for them
        (:func:`~dsn_core.faults.survivor_network`); a step that survivors redid after a fault
        has an attempt of each generation that computed it."""
        gens: dict[tuple[int, int], set[int]] = {}
        for t, i, g in self.receipts:
            gens.setdefault((t, i), set()).add(g)
        for t in sorted(diags):
            d = diags[t]
            if d.mission_complete:
                continue
            task_net = sc.task(d.eta_next).network
            for g in sorted(set().union(*(gens.get((t, i), set()) for i in task_net.members))):
                try:
                    net = survivor_network(sc, task_net, dead(t, g) if dead else ())
                except ReconfigurationError:
                    continue
                if any(g not in gens.get((t, i), ()) for i in net.members):
                    continue
                rows = [self.receipts[(t, i, g)] for i in net.members]
                if any(len(r) != net.L for r in rows):
                    continue
                yield t, net, np.array(rows, dtype=np.uint64).T.reshape(net.L, net.size)

    def pattern(self, sc: Scenario, diags: Mapping[int, TriggerStatus],
                dead: DeadIn | None = None) -> RecordedReceipts:
        """The receipt pattern of the decided steps (:meth:`attempts`, each under its
        network's name) and the late-mask decisions."""
        rec = RecordedReceipts()
        for t in sorted(diags):
            rec.note_known(t, diags[t].masks_through)
        for t, net, masks in self.attempts(sc, diags, dead):
            rec.record(t, masks, net.name)
        return rec

    def summary(self, sc: Scenario, diags: Mapping[int, TriggerStatus], *,
                rate: float | None, dead: DeadIn | None = None) -> dict[str, Any]:
        """The ``realtime`` entry of ``summary.json``: deadline misses per kind, late values,
        step latency, the achieved rate and the share of steps that met every deadline
        (``rate``: the run's, for the record; None if unknown).

        Step ``t`` is *on time* when every value of its consensus rounds arrived in time, the
        robot had the masks of step ``t`` when it decided ``t + 1``, and ``control(t + 1)``
        reached the plant before its tick. Its latency is from the release of ``y(t)`` to the
        arrival of ``control(t + 1)``. A decided step whose members' masks did not all come
        (a sensor that died in it, a run stopped before they came) is not on time: what it
        missed is unknown, so ``deadline_misses`` cannot count it and
        ``steps_without_masks`` does."""
        last = {t: (net, masks) for t, net, masks in self.attempts(sc, diags, dead)}
        short_rounds = missing = 0
        short_steps: set[int] = set()
        for t, (net, masks) in sorted(last.items()):    # each step's last attempt
            gap = full_masks(net) & ~masks
            bits = sum(_popcount(int(g)) for g in gap.flat)
            missing += bits
            short_rounds += int(np.count_nonzero(gap))
            if bits:
                short_steps.add(t)
        mask_late = sorted(t for t, d in diags.items() if d.masks_through < t - 1)
        tm = self.timing
        latency = [tm[t + 1].control_in - tm[t].release for t in sorted(tm) if t + 1 in tm]
        late_control = sorted(t for t, s in tm.items() if s.control_late)
        steps = sorted(tm)
        span = tm[steps[-1]].release - tm[steps[0]].release if len(steps) > 1 else 0.0
        per_s = (len(steps) - 1) / span if span > 0 else None
        judged = [t for t in steps if t + 1 in tm]
        unknown = {t for t, d in diags.items() if not d.mission_complete and t not in last}
        on_time = [t for t in judged if t not in short_steps and not tm[t + 1].control_late
                   and (t + 1) not in mask_late and t not in unknown]
        return {
            'rate': rate,
            'wall_step_period_s': None if rate is None else sc.dt / rate,
            'steps_released': len(steps),
            'deadline_misses': {
                'consensus_values': missing,
                'consensus_rounds': short_rounds,
                'steps_with_missed_values': len(short_steps),
                'control': len(late_control),
                'masks': len(mask_late),
            },
            'steps_without_masks': len(unknown),
            'late_values': int(sum(self.late.values())),
            'step_latency_s': {'p50': percentile(latency, 50), 'p99': percentile(latency, 99),
                               'max': max(latency) if latency else None},
            'achieved_steps_per_second': per_s,
            'achieved_rate': None if per_s is None else per_s * sc.dt,
            'steps_on_time': len(on_time),
            'steps_judged': len(judged),
            'on_time_fraction': len(on_time) / len(judged) if judged else None,
            'first_late_steps': sorted(set(judged) - set(on_time))[:20],
        }
