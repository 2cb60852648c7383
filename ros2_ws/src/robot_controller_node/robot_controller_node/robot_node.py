"""The robot: Algorithm 1 (event-triggered task switching) over ROS 2 topics (SPEC section 3).

Per step ``t`` (lock-step; see docs/PROTOCOL.md) the node waits for the reporting sensor's
``x_hat_s(t)`` (and, in the simulation-only ``oracle`` bound mode, the plant's ``x(t)``), runs
:meth:`~dsn_core.controller.TaskSwitchController.step`, and publishes, in this order: the task
message ``M`` (only at a switch, to ``V_eta | V_eta+1``), the control ``u(t)`` with the task
epoch ``eta_next`` and the mission-complete flag, and the per-step diagnostics.
"""

from __future__ import annotations

from std_msgs.msg import Float64MultiArray

from dsn_core.bounds import BOUND_MODES
from dsn_core.controller import TaskSwitchController
from dsn_msgs_py import topics
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import (
    Control,
    Diagnostics,
    Estimate,
    GroundTruth,
    PLANT,
    RECORDER,
    ROBOT,
    TaskMessage,
)
from dsn_msgs_py.runtime import (
    cached_scenario,
    choice,
    existing_scenario,
    LockStepNode,
    run,
    scenario_path,
)

#: Parameter defaults (see config/robot_node.yaml).
DEFAULTS = {'scenario': '', 'bounds': 'tight'}


class RobotNode(LockStepNode):
    """The robot controller node; parameters ``scenario``, ``bounds``."""

    def __init__(self, *, node_name: str = 'robot', **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)
        path = str(self.param('scenario', DEFAULTS['scenario'],
                              'scenario YAML (path, or a name in scenarios/; empty = seed)',
                              validate=existing_scenario))
        self.mode = str(self.param(
            'bounds', DEFAULTS['bounds'],
            'bound mode of the trigger: tight | paper | oracle (oracle: simulation only)',
            validate=choice(BOUND_MODES)))
        sc = cached_scenario(str(scenario_path(path)))
        self.scenario = sc
        self.controller = TaskSwitchController(sc, bounds=self.mode)
        self.reporters = sorted({t.network.reporting for t in sc.tasks})
        recipients = set()
        for a, b in zip(sc.tasks[:-1], sc.tasks[1:], strict=True):
            recipients |= set(a.network.members) | set(b.network.members)
        self.t = 1
        self.reports: dict[int, Estimate] = {}
        self.truth: dict[int, GroundTruth] = {}

        self.pub_task = self.create_publisher(Float64MultiArray, topics.TASK,
                                              topics.QOS[topics.TASK])
        self.pub_control = self.create_publisher(Float64MultiArray, topics.CONTROL,
                                                 topics.QOS[topics.CONTROL])
        self.pub_diag = self.create_publisher(Float64MultiArray, topics.DIAGNOSTICS,
                                              topics.QOS[topics.DIAGNOSTICS])
        self.sub_report = self.create_subscription(Float64MultiArray, topics.REPORT,
                                                   self._on_report, topics.QOS[topics.REPORT],
                                                   raw=True)
        # Always subscribed (so the plant can count on it); used by the oracle mode only.
        self.sub_truth = self.create_subscription(Float64MultiArray, topics.GROUND_TRUTH,
                                                  self._on_truth,
                                                  topics.QOS[topics.GROUND_TRUTH], raw=True)
        self.require(self.pub_task.get_subscription_count, len(recipients), 'task subscribers')
        self.require(self.pub_control.get_subscription_count, 2,
                     'control subscribers (plant, recorder)')
        self.require(self.pub_diag.get_subscription_count, 1,
                     'diagnostics subscribers (recorder)')
        self.require(self.sub_report.get_publisher_count, len(self.reporters),
                     'report publishers (reporting sensors)')
        self.require(self.sub_truth.get_publisher_count, 1, 'ground-truth publisher (plant)')
        # The start-up barrier: every sensor process, the plant and the recorder.
        ids = sorted({i for t in sc.tasks for i in t.network.members})
        self.start_gate(ROBOT, coordinate=[*ids, PLANT, RECORDER])

    def _on_report(self, msg: bytes) -> None:
        try:
            e = Estimate.decode(msg, n=self.scenario.n, senders=self.reporters)
            want = self.scenario.task(self.controller.eta).network.reporting
            # Lock-step: report(t + 1) cannot exist before control(t) is out, so the only
            # report this step can use is the one of step t, from the task's reporting sensor.
            self._check_step('report', e.t, self.reports, ahead=0)
            if e.sender != want or e.epoch != self.controller.eta:
                raise DecodeError('report', f'(t={e.t}, sender={e.sender}, epoch={e.epoch}) '
                                  f'but step {self.t} expects sensor {want} in task '
                                  f'{self.controller.eta}', code='unexpected')
        except DecodeError as exc:
            self._reject(exc)
            return
        self.reports[e.t] = e
        self._advance()

    def _on_truth(self, msg: bytes) -> None:
        if self.mode != 'oracle':
            return
        try:
            g = GroundTruth.decode(msg, n=self.scenario.n)
            # x(t + 1) may arrive while step t waits for its report: one step ahead at most.
            self._check_step('ground_truth', g.t, self.truth, ahead=1)
        except DecodeError as exc:
            self._reject(exc)
            return
        self.truth[g.t] = g
        self._advance()

    def _check_step(self, kind: str, t: int, buffer: dict[int, object], *, ahead: int) -> None:
        """Raise unless step ``t`` is between the current step and ``ahead`` steps later and
        not buffered yet."""
        if t < self.t or self.controller.done:
            raise DecodeError(kind, f'step {t} is done (at step {self.t})', code='stale')
        if t in buffer:
            raise DecodeError(kind, f'step {t} already received', code='duplicate')
        if t > self.t + ahead:
            raise DecodeError(kind, f'step {t} while at step {self.t}', code='future')

    def _reject(self, exc: DecodeError) -> None:
        self.reject(exc)

    def on_ready(self) -> None:
        """Nothing to send first: step 1 starts with the reporting sensor's report."""
        self._advance()

    def _advance(self) -> None:
        if not self.ready or self.controller.done:
            return
        t = self.t
        rep = self.reports.get(t)
        if rep is None:
            return
        x_true = None
        if self.mode == 'oracle':
            g = self.truth.get(t)
            if g is None:
                return
            x_true = g.x
            del self.truth[t]
        del self.reports[t]
        dec = self.controller.step(t, rep.xhat, x_true=x_true)
        if dec.handover is not None:
            h = dec.handover
            self.pub_task.publish(TaskMessage(t=h.t, eta=h.eta, reporting=h.reporting,
                                              recipients=h.recipients, xhat=h.xhat).encode())
        self.pub_control.publish(Control(t=t, eta_next=dec.eta_next, u=dec.u,
                                         mission_complete=dec.mission_complete).encode())
        b = dec.bounds
        self.pub_diag.publish(Diagnostics(
            t=t, eta=dec.eta, eta_next=dec.eta_next, m=dec.m, f=dec.f, h_e=b.h_e, h_c=b.h_c,
            g_e=dec.g_e, g_c=dec.g_c, hbar_e=b.hbar_e, hbar_c=b.hbar_c, dwell=dec.dwell_count,
            hit=dec.hit, mission_complete=dec.mission_complete, r=dec.r_eval).encode())
        self.t += 1
        if dec.mission_complete:
            self.get_logger().info(f'mission complete at step {t}')


def main(args: list[str] | None = None) -> None:
    """Entry point (``robot_node``): ``--ros-args -p scenario:=... -p bounds:=tight``."""
    run(RobotNode, args)


if __name__ == '__main__':
    main()
