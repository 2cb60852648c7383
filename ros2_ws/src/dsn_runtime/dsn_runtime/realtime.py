"""Wall-clock pieces of the real-time mode (SPEC 8.1, docs/PROTOCOL.md "Real time").

In real time the plant releases step ``t`` at its tick, one wall step ``dt / rate`` after the
previous tick (or when ``control(t)`` arrives, if later), and each sensor runs its ``L`` consensus
rounds against deadlines inside the step: a round closes when every neighbour's value is in or
when its deadline passes, and uses what arrived (SPEC 5.6). The deadline rule
(:func:`round_deadline`) is a *step* deadline, ``budget * period`` after the sensor began the
step, shared out adaptively: round ``l`` of ``L`` may wait about twice its fair share of the
time left, never past the step deadline. (Measured when the mode was designed: fixed slots per
round put only 67-89 % of steps fully on time at 100 Hz, because the first slot also absorbs
the measurement's delay; the adaptive rule 99.2-99.8 %.)

Nothing here decides a number of the run: the receipt masks the deadlines produce are recorded
and replayed (:class:`dsn_core.loss.RecordedReceipts`), so a real-time run is reproduced bit for
bit from its bag; only the timing itself is not reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import time
from typing import Any

#: Default speed of a real-time run, a multiple of the scenario's own rate, and its range.
DEFAULT_RATE = 1.0
RATE_RANGE = (0.01, 1000.0)
#: Default share of the wall step period the ``L`` rounds may use (the rest is the report, the
#: robot's decision and the control's way to the plant, about a millisecond at the median).
#: 0.7: at 100 Hz with the sensors grouped by network, four interleaved pairs put 99.5-100 %
#: of the steps on time against 98.9-99.4 % with 0.5 (docs/PERFORMANCE.md, *Real time*): the
#: misses were early rounds whose fair share of 0.5 was 2 ms. The robot's ``mask_wait``
#: defaults to it (the masks of a slow sensor's neighbours come at the step deadline).
DEFAULT_BUDGET = 0.7
#: A round may wait this many times its fair share of the step time left.
FAIR_SHARE_FACTOR = 2.0


def wall_period(dt: float, rate: float) -> float:
    """The wall-clock step period (s) of a scenario step ``dt`` run at ``rate`` times real
    time."""
    if not rate > 0:
        raise ValueError(f'rate must be > 0, got {rate!r}')
    return dt / rate


def round_deadline(now: float, step_deadline: float, rounds_left: int) -> float:
    """The deadline of the round that starts at ``now`` with ``rounds_left`` rounds (this one
    included) to go before ``step_deadline``: ``min(step_deadline, now + 2 (step_deadline -
    now) / rounds_left)``; a round that starts late gets ``now`` (it closes with what is in)."""
    left = step_deadline - now
    if left <= 0:
        return now
    return min(step_deadline, now + FAIR_SHARE_FACTOR * left / max(rounds_left, 1))


class OneShot:
    """A one-shot alarm on a node timer made once (timers are not created in callbacks:
    creating one while the context shuts down has crashed a node): :meth:`at` arms it for a
    monotonic time, :meth:`cancel` disarms it; ``callback`` runs on the node's executor."""

    def __init__(self, node: Any, callback: Callable[[], None]) -> None:
        self._callback = callback
        self.due: float | None = None
        self._timer = node.create_timer(1.0, self._fire, autostart=False)

    def at(self, when: float) -> None:
        """Fire at monotonic time ``when`` (at once if it has passed); replaces any earlier
        arming."""
        self.due = when
        delay = max(when - time.monotonic(), 1e-5)
        self._timer.timer_period_ns = int(delay * 1e9)
        self._timer.reset()

    def cancel(self) -> None:
        """Disarm."""
        self.due = None
        self._timer.cancel()

    def _fire(self) -> None:
        self._timer.cancel()
        if self.due is None:
            return
        self.due = None
        self._callback()


@dataclass
class DelayedOutlet:
    """Fault injection (a sensor's ``publish_delay``): frames go out ``delay`` seconds after
    :meth:`publish`, in order, through ``send``."""

    send: Callable[[bytes], None]
    delay: float
    alarm: OneShot | None = None

    def __post_init__(self) -> None:
        self._queue: list[tuple[float, bytes]] = []

    def bind(self, node: Any) -> DelayedOutlet:
        """Create the alarm on ``node`` (once, at start-up)."""
        self.alarm = OneShot(node, self._flush)
        return self

    def publish(self, frame: bytes) -> None:
        """Queue ``frame`` for ``delay`` seconds from now."""
        assert self.alarm is not None
        self._queue.append((time.monotonic() + self.delay, frame))
        if len(self._queue) == 1:
            self.alarm.at(self._queue[0][0])

    def _flush(self) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now + 1e-4:
            self.send(self._queue.pop(0)[1])
        if self._queue and self.alarm is not None:
            self.alarm.at(self._queue[0][0])
