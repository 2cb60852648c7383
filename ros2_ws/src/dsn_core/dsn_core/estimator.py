"""The sensor side: Algorithm 2 of the paper as pure per-step functions (SPEC section 4).

A sensor node calls, at step ``t``:

1. :meth:`SensorEstimator.receive_handover` if the robot's task message ``M`` arrived at ``t``;
2. :meth:`SensorEstimator.local_update` with its measurement ``y_i(t)`` (predicted control and
   the innovation step; returns ``x_bar_{i,0} = x_tilde_i``);
3. ``L`` times :func:`consensus_round` with the neighbours' values of the previous round;
4. :meth:`SensorEstimator.finish_step` with ``x_bar_{i,L}``, which becomes ``x_hat_i(t+1)``.

The ROS sensor node calls exactly these functions in this order. The ROS-free simulator calls
the same ones, except that it runs each round for all members at once with
:func:`network_round`, which performs each member's :func:`consensus_round` operation for
operation; so both produce bit-identical estimates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from operator import itemgetter

import numpy as np
from numpy.typing import NDArray

from dsn_core.faults import survivor_network
from dsn_core.scenario import Network, Scenario

Array = NDArray[np.float64]


def feedback_control(K: Array, xhat: Array, r: Array, u_r: Array) -> Array:
    """``u = K (x_hat - r) + u_r``: the robot's control and the sensors' predicted control."""
    return K @ (xhat - r) + u_r


def measure(C: Array, x: Array, v: Array) -> Array:
    """``y_i = C_i x + v_i``."""
    return C @ x + v


def local_update(A: Array, B: Array, G_i: Array, C_i: Array, xhat: Array, u_hat: Array,
                 y: Array) -> Array:
    """``x_tilde_i = A x_hat_i + B u_hat_i + G_i (y_i - C_i x_hat_i)`` (Algorithm 2)."""
    return A @ xhat + B @ u_hat + G_i @ (y - C_i @ xhat)


_first = itemgetter(0)

#: A consensus value ``x_bar_{i,l}``: the state's ``n`` components as Python floats.
Value = tuple[float, ...]


def as_value(x: Array | Sequence[float]) -> Value:
    """``x`` as a :data:`Value` (the same doubles)."""
    return x if type(x) is tuple else tuple(np.asarray(x, dtype=np.float64).tolist())


def consensus_round(own: Array | Value, neighbours: Sequence[tuple[int, Array | Value]],
                    alpha: float) -> Value:
    """One round ``x_i <- x_i - alpha sum_j (x_i - x_j)``, component by component.

    The sum runs over the neighbours in ascending id, accumulated left to right, so that every
    implementation rounds identically (SPEC section 4). Values are :data:`Value` tuples (or
    1-D arrays, converted): each component is the IEEE double operation numpy's elementwise
    ``own - alpha * ((own - x_j1) + (own - x_j2) + ...)`` performs (the same bits, ``-0.0``
    included: the sum starts as ``0 + d``), without numpy's per-call cost on an ``n = 4``
    vector, ten times a step in every sensor.
    """
    own = as_value(own)
    acc: list[float] | None = None
    for _, xj in sorted(neighbours, key=_first):
        xj = as_value(xj)
        if len(xj) != len(own):
            raise ValueError(f'a neighbour value of {len(xj)} components, expected {len(own)}')
        if acc is None:
            acc = [(o - x) + 0.0 for o, x in zip(own, xj, strict=True)]
        else:
            acc = [a + (o - x) for a, o, x in zip(acc, own, xj, strict=True)]
    if acc is None:
        acc = [0.0] * len(own)
    return tuple([o - alpha * a for o, a in zip(own, acc, strict=True)])


def network_round(x: Array, index: NDArray[np.intp], heard: NDArray[np.bool_] | None,
                  alpha: float) -> Array:
    """:func:`consensus_round` of every member of a network at once, bit for bit.

    Parameters
    ----------
    x : (N, n) array
        The members' values of the previous round (members ascending).
    index : (D, N) int array
        ``index[k, a]``: the position of member ``a``'s ``k``-th neighbour (ascending id),
        ``D`` the largest degree; slots past a member's degree are never used
        (:func:`dsn_core.loss.round_slots`).
    heard : (D, N) bool array or None
        Which slots this round uses (a neighbour whose value arrived); ``None``: every slot
        (a regular graph, nothing lost).
    alpha
        The network's consensus weight.

    Returns the ``(N, n)`` values of this round. Each member's row is the IEEE operations of
    :func:`consensus_round` in its order: the sum ``0 + d_1 + d_2 + ...`` of the used
    differences ``d_k = own - x_k`` over the slots in ascending neighbour id (``0 + d`` is the
    scalar ``d + 0.0``; a slot not used adds nothing), then ``own - alpha * sum``. So the
    ROS-free loop costs a few numpy calls a round instead of a Python call per member, with
    the numbers each sensor node computes alone (``tests/test_core_sim.py``).
    """
    acc = np.zeros_like(x)
    for k in range(index.shape[0]):
        d = np.subtract(x, x.take(index[k], axis=0))
        if heard is None:
            acc += d
        else:
            np.add(acc, d, out=acc, where=heard[k][:, None])
    acc *= alpha
    return np.subtract(x, acc, out=acc)


@dataclass(frozen=True)
class HandOver:
    """The robot's task message ``M_eta = {eta, x_hat_{s_{eta-1}}(t), s_eta}`` sent at step ``t``.

    ``recipients`` is ``V_{eta-1} | V_eta`` in ascending order (live sensors only).
    ``members`` is ``V_eta`` when some of the task network's sensors are dead (the survivors;
    the network is re-designed for them, :mod:`dsn_core.faults`), ``None`` otherwise.
    """

    eta: int
    t: int
    xhat: Array
    reporting: int
    recipients: tuple[int, ...]
    members: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Reconfiguration:
    """The robot's announcement while it waits for ``x_hat_s(t)``: task ``eta`` goes on with
    ``members`` only (``reporting`` reports); the survivors redo the steps from ``redo`` on
    (:class:`~dsn_core.faults.Fault`)."""

    eta: int
    t: int
    members: tuple[int, ...]
    reporting: int
    redo: int = 0


class SensorEstimator:
    """State of sensor ``sensor_id`` running Algorithm 2.

    Attributes
    ----------
    eta : int
        The task the sensor believes is in force (1-based).
    t_start : int
        ``t_{eta-1}``: the step the task began (``t_0 = 1``).
    active : bool
        Whether the sensor measures, computes and communicates.
    xhat : (n,) array
        ``x_hat_i(t)`` at the start of the current step.
    """

    def __init__(self, scenario: Scenario, sensor_id: int, xhat1: Array) -> None:
        self.scenario = scenario
        self.id = sensor_id
        self.eta = 1
        self.t_start = 1
        self.active = sensor_id in scenario.task(1).network.members
        self.xhat = np.array(xhat1, dtype=float)
        #: The task's network re-designed for its survivors, when some members died.
        self.override: Network | None = None
        self._net_eta = 1
        self._net = scenario.task(1).network

    def _survivors(self, eta: int, members: tuple[int, ...] | None) -> Network | None:
        task_net = self.scenario.task(eta).network
        if members is None or members == task_net.members:
            return None
        dead = set(task_net.members) - set(members)
        return survivor_network(self.scenario, task_net, dead)

    def receive_handover(self, msg: HandOver) -> None:
        """Apply task message ``M_eta`` received at step ``msg.t`` (before the update)."""
        members = self.scenario.task(msg.eta).network.members if msg.members is None \
            else msg.members
        self.eta = msg.eta
        if self.id in members:
            self.t_start = msg.t
            self.active = True
            self.xhat = np.array(msg.xhat, dtype=float)
            self.override = self._survivors(msg.eta, msg.members)
        else:
            self.active = False
            self.override = None

    def apply_reconfiguration(self, msg: Reconfiguration) -> None:
        """Go on in task ``msg.eta`` with the survivor network (the estimate is kept)."""
        self.override = self._survivors(msg.eta, msg.members)
        self.active = self.id in msg.members

    def reference_at(self, t: int) -> tuple[Array, Array]:
        """``r(t), u_r(t)`` of the task in force (held after its end)."""
        return self.scenario.task(self.eta).reference.at(t - self.t_start)

    def local_update(self, t: int, y: Array) -> Array:
        """Predicted control and innovation step at ``t``; returns ``x_bar_{i,0}``."""
        sc = self.scenario
        net = self.net
        r, u_r = self.reference_at(t)
        u_hat = feedback_control(sc.K, self.xhat, r, u_r)
        return local_update(sc.A, sc.B, net.gains[self.id], sc.sensors[self.id].C, self.xhat,
                            u_hat, y)

    def consensus(self, own: Array | Value,
                  neighbours: Sequence[tuple[int, Array | Value]]) -> Value:
        """One consensus round with the task's ``alpha``."""
        return consensus_round(own, neighbours, self.net.alpha)

    def finish_step(self, xbar_L: Array | Value) -> None:
        """``x_hat_i(t+1) = x_bar_{i,L}``."""
        self.xhat = np.array(xbar_L, dtype=np.float64)

    @property
    def net(self) -> Network:
        """The network in force: the task's, or its survivor re-design."""
        o = self.override
        if o is not None:
            return o
        if self._net_eta != self.eta:  # the task's network, looked up once per task
            self._net_eta, self._net = self.eta, self.scenario.task(self.eta).network
        return self._net

    @property
    def network(self) -> tuple[int, ...]:
        """Members of the network in force."""
        return self.net.members

    @property
    def neighbours(self) -> tuple[int, ...]:
        """Neighbours in the network in force, ascending."""
        return self.net.neighbours(self.id)

    @property
    def rounds(self) -> int:
        """``L`` of the network in force."""
        return self.net.L

    @property
    def is_reporting(self) -> bool:
        """Whether this sensor sends ``x_hat_i(t+1)`` to the robot."""
        return self.active and self.net.reporting == self.id
