"""What a run with receipts records beyond its rows (the live recorder and ``dsn-nav replay``
share this): every member's receipt masks and late values by step, the plant's timing of each
step (real time), and from them the realised receipt pattern and the real-time summary.

The pattern (:meth:`RealTimeLog.pattern`) is what :func:`dsn_core.simulate.simulate` needs to
reproduce the run bit for bit: the masks of every step (from the members' estimates) and, for
the decisions the robot took without the previous step's masks, how far they were known
(``TriggerStatus.masks_through``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsn_core.errors import ReconfigurationError
from dsn_core.faults import Fault, network_in_force
from dsn_core.loss import full_masks, RecordedReceipts
from dsn_core.scenario import Scenario
from dsn_msgs_py.messages import Estimate, StepTiming, TriggerStatus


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

    def pattern(self, sc: Scenario, diags: Mapping[int, TriggerStatus],
                faults: Sequence[Fault] = ()) -> RecordedReceipts:
        """The receipt pattern of the decided steps: the masks of every step whose members'
        masks are all in, of one configuration, and the late-mask decisions.

        A step's consensus ran over ``eta_next``'s network and, if survivors redid it after
        faults, again over each re-design (:func:`~dsn_core.faults.network_in_force` with the
        faults found so far): each attempt whose masks are complete is recorded under its
        network, the last one last."""
        rec = RecordedReceipts()
        gens: dict[tuple[int, int], list[int]] = {}
        for t, i, g in self.receipts:
            gens.setdefault((t, i), []).append(g)
        for t in sorted(diags):
            d = diags[t]
            rec.note_known(t, d.masks_through)
            if d.mission_complete:
                continue
            seen: set[str] = set()
            for j in range(len(faults) + 1):
                try:
                    net = network_in_force(sc, d.eta_next, faults[:j], t)
                except ReconfigurationError:
                    break                   # the survivors stopped: no step t over them
                if net.name in seen:
                    continue
                seen.add(net.name)
                common = set.intersection(*(set(gens.get((t, i), ())) for i in net.members))
                if not common:
                    continue
                g = max(common)
                rows = [self.receipts[(t, i, g)] for i in net.members]
                if any(len(r) != net.L for r in rows):
                    continue
                rec.record(t, np.array(rows, dtype=np.uint64).T.reshape(net.L, net.size),
                           net.name)
        return rec

    def summary(self, sc: Scenario, diags: Mapping[int, TriggerStatus], *,
                rate: float | None, faults: Sequence[Fault] = ()) -> dict[str, Any]:
        """The ``realtime`` entry of ``summary.json``: deadline misses per kind, late values,
        step latency, the achieved rate and the share of steps that met every deadline
        (``rate``: the run's, for the record; None if unknown).

        Step ``t`` is *on time* when every value of its consensus rounds arrived in time, the
        robot had the masks of step ``t`` when it decided ``t + 1``, and ``control(t + 1)``
        reached the plant before its tick. Its latency is from the release of ``y(t)`` to the
        arrival of ``control(t + 1)``."""
        pattern = self.pattern(sc, diags, faults)
        short_rounds = missing = 0
        short_steps: set[int] = set()
        for t in pattern.steps():
            net = network_in_force(sc, diags[t].eta_next, faults, t)
            masks = pattern.masks(net, t)       # the step's last attempt (if complete)
            if masks is None:
                continue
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
        on_time = [t for t in judged if t not in short_steps and not tm[t + 1].control_late
                   and (t + 1) not in mask_late]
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
