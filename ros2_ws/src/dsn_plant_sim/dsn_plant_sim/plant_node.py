"""The plant simulator: holds the true state and draws the noise (SPEC sections 1 and 8).

At start-up (once every endpoint has matched) it publishes the ground truth ``x(1)``. Then, on
the robot's control ``u(t)`` (lock-step; see docs/PROTOCOL.md):

* if the mission is complete, or ``t`` is the horizon: it publishes the mission end;
* otherwise it publishes each active sensor's measurement ``y_i(t) = C_i x(t) + v_i(t)``
  (active = members of the network of ``eta_next``, the epoch the control carries, which the
  measurement carries on), the clock ``t * T``, then steps ``x(t+1) = A x(t) + B u(t) + w(t)``
  and publishes the ground truth ``x(t+1)``.

``w`` and every ``v_i`` come from the named seed streams of :mod:`dsn_core.rng`, so the numbers
are those of :func:`dsn_core.simulate.simulate`.

Real time (``realtime:=true``, docs/PROTOCOL.md "Real time"): step ``t`` is *released* (the
above done for ``control(t)``) at its tick, one wall step period ``dt / rate`` after the
previous tick, or when ``control(t)`` arrives if that is later. A control that misses its tick
is counted (``control_late``) and the plant holds ``x(t)`` until it comes: it never applies
another control, so the state is always the one :func:`~dsn_core.simulate.simulate` computes,
and the tight bound keeps its assumptions (``u(t) = K (x_hat_s(t) - r(t)) + u_r(t)`` is what
acts). The plant's time stood still meanwhile, so the next tick is one period after that late
release (no catch-up burst: one late control costs one late step). Each release is recorded
on ``timing`` (``StepTiming``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from dsn_core import rng
from dsn_core.estimator import measure
from dsn_core.simulate import plant_step
from dsn_msgs_py import topics, views
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import (
    clock_frame,
    Control,
    GroundTruth,
    Measurement,
    MissionEnd,
    PLANT,
    StepTiming,
)
from dsn_runtime import realtime
from dsn_runtime.runtime import (
    cached_scenario,
    existing_scenario,
    LockStepNode,
    run,
    scenario_path,
)

#: Parameter defaults (see config/plant_node.yaml).
DEFAULTS: dict[str, Any] = {'scenario': '', 'seed': -1, 'horizon': 0, 'realtime': False,
                            'rate': realtime.DEFAULT_RATE}


class PlantNode(LockStepNode):
    """The plant simulator node; parameters ``scenario``, ``seed``, ``horizon``."""

    def __init__(self, *, node_name: str = 'plant', **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)
        path = str(self.param('scenario', DEFAULTS['scenario'],
                              'scenario YAML (path, or a name in scenarios/; empty = seed)',
                              validate=existing_scenario))
        seed = int(self.param('seed', DEFAULTS['seed'],
                              "random seed of the run (-1 = the scenario file's seed)",
                              int_range=(-1, 2**31 - 1)))
        horizon = int(self.param('horizon', DEFAULTS['horizon'],
                                 "maximum number of steps (0 = the scenario file's horizon)",
                                 int_range=(0, 10_000_000)))
        self.realtime, rate = self.clock_params(
            'release step t at its wall-clock tick, one wall step after the previous one (or '
            'when control(t) arrives, if later: counted as late); false = lock-step (on each '
            'control)')
        sc = cached_scenario(str(scenario_path(path)))
        self.scenario = sc
        self.period = realtime.wall_period(sc.dt, rate)
        #: Real time: the monotonic time of step 1's release, the tick of the step waiting, and
        #: the control waiting for it with its arrival time.
        self.t0: float | None = None
        self.tick = 0.0
        self.waiting: tuple[Control, float] | None = None
        self.alarm = realtime.OneShot(self, self._release) if self.realtime else None
        self.seed = sc.seed if seed < 0 else seed
        self.horizon = sc.horizon if horizon == 0 else horizon
        self.ids = sc.sensor_ids
        self.w = rng.process_noise(sc, self.seed, self.horizon)
        self.v = {i: rng.measurement_noise(sc, self.seed, i, self.horizon) for i in self.ids}
        self.x = np.array(sc.x1, dtype=float)
        self.t = 1
        self.mission_over = False
        self.early: Control | None = None

        self.pub_meas = {i: self.publisher(topics.TYPES['measurement'],
                                           topics.measurement_topic(i),
                                           topics.QOS['measurement'])
                         for i in self.ids}
        self.pub_clock = self.publisher(topics.TYPES[topics.CLOCK], topics.CLOCK,
                                        topics.QOS[topics.CLOCK])
        self.pub_truth = self.publisher(topics.TYPES[topics.GROUND_TRUTH], topics.GROUND_TRUTH,
                                        topics.QOS[topics.GROUND_TRUTH])
        self.pub_end = self.publisher(topics.TYPES[topics.MISSION_END], topics.MISSION_END,
                                      topics.QOS[topics.MISSION_END])
        self.pub_timing = (self.publisher(topics.TYPES[topics.TIMING], topics.TIMING,
                                          topics.QOS[topics.TIMING]) if self.realtime else None)
        # The standard view of the true state (dsn_msgs_py.views), beside each ground truth,
        # in the coordinates of the task in force for that step.
        self.pub_odom = self.publisher(topics.TYPES[topics.ODOM_TRUTH], topics.ODOM_TRUTH,
                                       topics.QOS[topics.ODOM_TRUTH])
        self.proj = {k.index: views.Projection.of(k.D, sc.A, sc.dt) for k in sc.tasks}
        self.sub_control = self.subscribe(topics.TYPES[topics.CONTROL], topics.CONTROL,
                                          self._on_control, topics.QOS[topics.CONTROL])
        for i, pub in self.pub_meas.items():
            self.require_readers(pub, 1, f'measurement subscriber (sensor {i})')
        self.require_readers(self.pub_truth, 2, 'ground-truth subscribers (robot, recorder)')
        self.require_readers(self.pub_end, 1, 'mission-end subscriber (recorder)')
        if self.pub_timing is not None:
            self.require_readers(self.pub_timing, 1, 'timing subscriber (recorder)')
        self.require_readers(self.pub_clock, 0, 'clock subscribers')  # the bag's, if recorded
        self.require_readers(self.pub_odom, 0, 'true odometry readers')  # the bag's, if recorded
        self.require(self.sub_control.get_publisher_count, 1, 'control publisher (robot)')
        self.announce_alive('plant')
        self.start_gate(PLANT)

    def on_ready(self) -> None:
        """Publish ``x(1)``, then run a control that arrived before the gate opened."""
        self._publish_truth(1, 1)
        if self.early is not None:
            c, self.early = self.early, None
            if self.realtime:
                self.waiting = (c, time.monotonic())
                self._release()
            else:
                self._step(c)

    def _on_control(self, msg: bytes) -> None:
        try:
            c = Control.decode(msg, p=self.scenario.p)
            # Lock-step: control(t + 1) needs the measurements of t + 1, which come from here.
            if self.mission_over or c.t < self.t:
                raise DecodeError('control', f'step {c.t} is done (at step {self.t})',
                                  code='stale')
            if c.t > self.t:
                raise DecodeError('control', f'step {c.t} while at step {self.t}',
                                  code='future')
            if not 1 <= c.eta_next <= len(self.scenario.tasks):
                raise DecodeError('control', f'eta_next {c.eta_next} is not a task',
                                  code='content')
            if self.early is not None or self.waiting is not None:
                raise DecodeError('control', f'step {c.t} already received', code='duplicate')
        except DecodeError as exc:
            self.reject(exc)
            return
        if not self.ready:
            # The robot can be ready first: wait until every sensor's measurement topic (and
            # the recorder) has matched, or the measurements of step 1 would be lost.
            self.early = c
            return
        if self.realtime:
            self.waiting = (c, time.monotonic())
            self._release()
            return
        self._step(c)

    def _release(self) -> None:
        """Real time: release the waiting control's step at its tick (now, if it is past)."""
        if self.waiting is None or self.alarm is None or self.pub_timing is None:
            return
        c, arrived = self.waiting
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = self.tick = arrived
        tick = self.tick
        if now < tick:
            self.alarm.at(tick)
            return
        self.waiting = None
        t0 = self.t0
        late = arrived > tick
        self.pub_timing.publish(StepTiming(t=c.t, scheduled=tick - t0, control_in=arrived - t0,
                                           release=now - t0, control_late=late).encode())
        self.tick = (now if late else tick) + self.period
        self._step(c)

    def _step(self, c: Control) -> None:
        sc = self.scenario
        t = self.t
        k = t - 1
        if c.mission_complete or t >= self.horizon:
            self.pub_end.publish(MissionEnd(t=t, mission_complete=c.mission_complete,
                                            steps=t).encode())
            self.mission_over = True
            self.get_logger().info(f'mission end at step {t} (complete: {c.mission_complete})')
            return
        for i in sc.task(c.eta_next).network.members:
            y = measure(sc.sensors[i].C, self.x, self.v[i][k])
            self.pub_meas[i].publish(Measurement(t=t, epoch=c.eta_next, sensor=i, y=y)
                                     .encode(sc.dt))
        self.pub_clock.publish(clock_frame(t, sc.dt))
        self.x = plant_step(sc, self.x, c.u, self.w[k])
        self.t = t + 1
        self._publish_truth(self.t, c.eta_next)

    def _publish_truth(self, t: int, eta: int) -> None:
        """``x(t)`` on the ground-truth topic and as odometry (task ``eta``'s coordinates)."""
        dt = self.scenario.dt
        self.pub_truth.publish(GroundTruth(t=t, x=self.x).encode(dt))
        self.pub_odom.publish(views.odometry_frame(t, dt, self.x, self.proj[eta]))


def main(args: list[str] | None = None) -> None:
    """Entry point (``plant_node``): ``--ros-args -p scenario:=... -p seed:=1``."""
    run(PlantNode, args)


if __name__ == '__main__':
    main()
