"""Reference trajectories ``r(l), u(l)``, ``l = 1..T`` (SPEC sections 1 and 6).

Index convention: arrays are 0-based, so ``r[k]`` is the paper's ``r(k + 1)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Reference:
    """A reference trajectory satisfying ``r(l + 1) = A r(l) + B u(l)``.

    Attributes
    ----------
    r : (T, n) array
        Reference states, ``r[k] = r(k + 1)``.
    u : (T, p) array
        Reference inputs, ``u[k] = u(k + 1)``.
    """

    r: Array
    u: Array

    @property
    def length(self) -> int:
        """Number of samples ``T``."""
        return int(self.r.shape[0])

    def at(self, m: int) -> tuple[Array, Array]:
        """State and input at local step ``m >= 0`` (sample ``l = m + 1``).

        After the last sample the final state is held with ``u_r = 0``.
        """
        if m < self.length:
            return self.r[m], self.u[m]
        return self.r[-1], np.zeros_like(self.u[-1])


def dynamics_residual(A: Array, B: Array, ref: Reference) -> float:
    """Largest relative residual of ``r(l+1) - A r(l) - B u(l)`` over ``l = 1..T-1``."""
    if ref.length < 2:
        return 0.0
    pred = ref.r[:-1] @ A.T + ref.u[:-1] @ B.T
    scale = max(1.0, float(np.max(np.abs(ref.r))))
    return float(np.max(np.abs(ref.r[1:] - pred))) / scale


def equilibrium_residual(A: Array, B: Array, ref: Reference) -> float:
    """Relative size of ``A r(T) - r(T)`` and ``B u(T)``: zero when holding ``r(T)`` is exact."""
    rT, uT = ref.r[-1], ref.u[-1]
    scale = max(1.0, float(np.max(np.abs(rT))))
    return max(float(np.max(np.abs(A @ rT - rT))), float(np.max(np.abs(B @ uT)))) / scale


def spline_reference(A: Array, B: Array, *, position_index: Sequence[int],
                     velocity_index: Sequence[int], start: Array, end: Array,
                     via: Sequence[Array] = (), samples: int,
                     boundary: str = 'clamped') -> Reference:
    """Cubic-spline reference from ``start`` to ``end`` (positions), at rest at both ends.

    The spline passes through ``start``, the ``via`` points and ``end``, parametrized by
    cumulative chord length, and is sampled at ``l = 2..T-1``; the first and the last sample
    are repeated once (``p(1) = p(2)``, ``p(T) = p(T-1)``) so that the reference starts and ends
    exactly at rest. Velocities are forward differences ``v(l) = (p(l+1) - p(l)) / dt`` with
    ``v(T) = 0`` and the inputs solve ``r(l+1) = A r(l) + B u(l)`` in least squares
    (``u = B^+ (r(l+1) - A r(l))``; exact for a double integrator), ``u(T) = 0``.

    The sample period ``dt`` is read off ``A[position, velocity]``.
    """
    pos = list(position_index)
    vel = list(velocity_index)
    n = A.shape[0]
    dt = float(A[pos[0], vel[0]])
    points = np.vstack([np.asarray(start, float)] + [np.asarray(v, float) for v in via]
                       + [np.asarray(end, float)])
    chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.any(chords <= 0):
        chords = np.maximum(chords, 1e-12)
    knots = np.concatenate([[0.0], np.cumsum(chords)])
    knots = knots / knots[-1]
    # Imported here: scipy.interpolate costs ~0.5 s to import, and a process that unpickles a
    # designed Scenario (the ROS nodes) never needs it.
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(knots, points, bc_type=boundary)
    inner = samples - 2
    s = np.linspace(0.0, 1.0, inner)
    p_inner = spline(s)
    p_inner[0] = points[0]
    p_inner[-1] = points[-1]
    p = np.vstack([p_inner[:1], p_inner, p_inner[-1:]])
    v = np.zeros_like(p)
    v[:-1] = (p[1:] - p[:-1]) / dt
    r = np.zeros((samples, n))
    r[:, pos] = p
    r[:, vel] = v
    u = np.zeros((samples, B.shape[1]))
    Bp = np.linalg.pinv(B)
    u[:-1] = (r[1:] - r[:-1] @ A.T) @ Bp.T
    return Reference(r=r, u=u)
