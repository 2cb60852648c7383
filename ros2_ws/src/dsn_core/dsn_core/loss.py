"""Emulated message loss on the consensus links, and the Metropolis weighting that survives it.

The model (issue 6, ``docs/RELIABILITY.md``)
--------------------------------------------
Only the sensor-to-sensor consensus exchanges of Algorithm 2 (SPEC section 4, step 3) can be
lost; the plant's messages, the reporting sensor's estimate and the robot's task message ``M``
are reliable. In round ``l`` (``1..L``) of step ``t`` (1-based) the undirected link
``{a, b}`` of the task's graph is *used* -- both ``x_bar_{a,l-1}`` and ``x_bar_{b,l-1}`` get
through -- iff

    ``link_uniform(seed, t, l, a, b) >= p``,

and dropped otherwise (both directions at once), independently over links, rounds and steps
with probability ``p``. ``link_uniform`` is a counter-based hash, not a stateful generator, so
both ends of a link (and every other node) compute the same decision from public numbers
alone: a receiver knows whether to wait for a message, nobody waits for a dropped one, and all
nodes agree which links were used -- which is what the weighting below needs.

The weighting
-------------
On the subgraph of the links used in a round, with ``d_i`` the degree of ``i`` in that
subgraph, every member does

    ``x_i <- x_i + sum_{j in used N_i, ascending id} w_ij (x_j - x_i)``,
    ``w_ij = 1 / (1 + max(d_i, d_j))``                               (Metropolis weights)

i.e. ``x <- W x`` with ``W`` symmetric, doubly stochastic and with a positive diagonal for
every drop pattern (``w_ii = 1 - sum_j w_ij >= 1/(1 + d_i)``): the network average is kept
exactly (up to rounding), every ``x_i`` moves to a convex combination of its and its used
neighbours' values, and no global constant needs retuning when the graph thins. (``I - alpha
L_used`` would keep the average too, since ``lambda_max`` only shrinks when edges are removed;
Metropolis is the standard choice for time-varying graphs and is what issue 6 asks for.)
With no drops Metropolis equals ``I - alpha L`` exactly when the graph is ``k``-regular and
``alpha = 1/(1+k)`` (the seed scenario's rings: ``alpha = 1/3``); on other graphs (the
``mixed`` scenario's star) it is a different matrix, and the tight bounds, computed for
``I - alpha L``, are not certified for it even at ``p = 0``.

The tight bound is not certified under loss
-------------------------------------------
SPEC section 5.2's bounds assume the lossless consensus matrix ``(I - alpha L)^L`` every step.
Under loss the errors follow a different (random, time-varying) system, so the bound is *not*
certified: runs under loss count its violations (SPEC 5.4), they do not assume it holds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
from typing import Any
import zlib

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dsn_core.errors import LossModelError
from dsn_core.scenario import Network

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# splitmix64 (Steele, Lea, Flood 2014; Vigna's reference C): state increment and finaliser.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_MUL2 = np.uint64(0x94D049BB133111EB)
#: Domain tag xor-ed into the seed, so the link stream differs from any other use of the seed.
LOSS_TAG = zlib.crc32(b'dsn_nav/loss')
_TAG = np.uint64(LOSS_TAG)
_TWO_M53 = 2.0 ** -53
SEED_LIMIT = 2 ** 63

#: The note every loss-run output carries next to the bound figures.
NOT_CERTIFIED_NOTE = ('the tight bound assumes lossless consensus with W = I - alpha L; under '
                      'message loss it is NOT certified: its violations are measured and '
                      'reported, not excluded')


@dataclass(frozen=True)
class LossModel:
    """Independent per-link, per-round drops with probability ``probability``.

    Attributes
    ----------
    probability : float
        ``p`` in ``[0, 1)``: the probability that a link is dropped in one round.
    seed : int
        Seed of the link stream of *one run*, in ``[0, 2^63)``. The command line and the
        sweep use the run's scenario seed; :func:`dsn_core.montecarlo.run_montecarlo` gives run
        ``j`` the model :meth:`for_run` ``(j)`` (seed ``seed + j``, as the noise streams).
    """

    probability: float
    seed: int

    def __post_init__(self) -> None:
        p = self.probability
        if isinstance(p, bool) or not isinstance(p, int | float | np.floating | np.integer):
            raise LossModelError('probability', f'must be a number, got {p!r}')
        if not (math.isfinite(float(p)) and 0.0 <= float(p) < 1.0):
            raise LossModelError('probability', f'must lie in [0, 1), got {p!r}')
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, int | np.integer):
            raise LossModelError('seed', f'must be an integer, got {s!r}')
        if not 0 <= int(s) < SEED_LIMIT:
            raise LossModelError('seed', f'must lie in [0, 2^63), got {s!r}')
        object.__setattr__(self, 'probability', float(p))
        object.__setattr__(self, 'seed', int(s))

    def for_run(self, offset: int) -> LossModel:
        """The model of run ``offset`` of a Monte Carlo experiment: seed ``seed + offset``."""
        return LossModel(self.probability, self.seed + offset)

    def link_used(self, t: int, rnd: int, a: int, b: int) -> bool:
        """Whether link ``{a, b}`` carries round ``rnd`` of step ``t`` (``u >= p``)."""
        return bool(link_uniform(self.seed, t, rnd, a, b) >= self.probability)


def _mix(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """One splitmix64 output: ``z += golden``, then the xor-shift-multiply finaliser."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MUL1
    z = (z ^ (z >> np.uint64(27))) * _MUL2
    return z ^ (z >> np.uint64(31))


def _as_u64(name: str, value: ArrayLike) -> NDArray[np.uint64]:
    """Non-negative integers (scalars or arrays) as a >= 1-d uint64 array, validated."""
    arr = np.asarray(value)
    if arr.dtype == object:
        # Python ints beyond int64 (seeds up to 2^64 - 1).
        if not all(isinstance(v, int | np.integer) and 0 <= int(v) < 2 ** 64 for v in arr.flat):
            raise LossModelError(name, 'must be integers in [0, 2^64)')
        return np.atleast_1d(np.array([int(v) for v in arr.flat], dtype=np.uint64)
                             .reshape(arr.shape))
    if arr.dtype.kind == 'u':
        return np.atleast_1d(arr.astype(np.uint64))
    if arr.dtype.kind != 'i':
        raise LossModelError(name, f'must be integers, got dtype {arr.dtype}')
    if arr.size and int(arr.min()) < 0:
        raise LossModelError(name, f'must be non-negative, got {int(arr.min())}')
    return np.atleast_1d(arr.astype(np.uint64))


def link_uniform(seed: ArrayLike, t: ArrayLike, rnd: ArrayLike, a: ArrayLike,
                 b: ArrayLike) -> Any:
    """The uniform number in ``[0, 1)`` deciding link ``{a, b}`` in round ``rnd`` of step ``t``.

    A counter-based hash: with ``mix`` the splitmix64 output function
    (``z += 0x9E3779B97F4A7C15; z = (z ^ z>>30) * 0xBF58476D1CE4E5B9;
    z = (z ^ z>>27) * 0x94D049BB133111EB; z ^= z>>31``, all modulo 2^64),

        ``h = mix(seed ^ LOSS_TAG); h = mix(h ^ t); h = mix(h ^ rnd);``
        ``h = mix(h ^ min(a, b)); h = mix(h ^ max(a, b)); u = (h >> 11) * 2^-53``

    ``LOSS_TAG = crc32(b'dsn_nav/loss')``. Symmetric in ``a, b``; depends on nothing but its
    arguments, so every node, in any order, computes the same ``u``. A few lines in any
    language reproduce it bit for bit.

    Parameters
    ----------
    seed, t, rnd, a, b
        Non-negative integers or integer arrays, broadcast together: the loss seed of the run,
        the 1-based step, the 1-based consensus round and the two sensor ids.

    Returns
    -------
    float or ndarray of float64
        A Python float if every argument is a scalar, else an array of the broadcast shape.
        Element ``k`` of a vectorised call equals the scalar call on element ``k``'s arguments,
        exactly (the scalar path runs the same uint64 array code on 1-element arrays).
    """
    scalar = all(np.ndim(v) == 0 for v in (seed, t, rnd, a, b))
    s_, t_, l_, a_, b_ = np.broadcast_arrays(
        _as_u64('seed', seed), _as_u64('t', t), _as_u64('rnd', rnd), _as_u64('a', a),
        _as_u64('b', b))
    lo = np.minimum(a_, b_)
    hi = np.maximum(a_, b_)
    h = _mix(s_ ^ _TAG)
    for v in (t_, l_, lo, hi):
        h = _mix(h ^ v)
    u = (h >> np.uint64(11)).astype(np.float64) * _TWO_M53
    if scalar:
        return float(u.reshape(-1)[0])
    return u


def _edge_arrays(network: Network) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The two end ids of every edge of ``network`` (edge order of ``network.edges``)."""
    if not network.edges:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    e = np.array(network.edges, dtype=np.int64)
    return e[:, 0], e[:, 1]


def link_mask(network: Network, seeds: ArrayLike, t: int, rnd: int,
              probability: float) -> BoolArray:
    """Which links of ``network`` are used in round ``rnd`` of step ``t``, for many runs.

    Parameters
    ----------
    network
        The task's network; links in the order of ``network.edges``.
    seeds : int or (R,) array of int
        The loss seed of every run.
    t, rnd
        1-based step and consensus round.
    probability
        The drop probability ``p``.

    Returns
    -------
    (R, E) bool array (``(E,)`` for a scalar seed)
        ``True`` where ``link_uniform(seed_r, t, l, a_e, b_e) >= p``.
    """
    ea, eb = _edge_arrays(network)
    s = np.asarray(seeds)
    if s.ndim == 0:
        if ea.size == 0:
            return np.zeros(0, dtype=bool)
        return np.asarray(link_uniform(s, t, rnd, ea, eb) >= probability)
    if ea.size == 0:
        return np.zeros((s.shape[0], 0), dtype=bool)
    u = link_uniform(s[:, None], t, rnd, ea[None, :], eb[None, :])
    return np.asarray(u >= probability)


def used_links(network: Network, loss: LossModel, t: int,
               rnd: int) -> tuple[tuple[int, int], ...]:
    """The links of ``network`` used in round ``rnd`` of step ``t`` (``(min, max)`` id pairs)."""
    mask = link_mask(network, loss.seed, t, rnd, loss.probability)
    return tuple((min(a, b), max(a, b)) for (a, b), ok in zip(network.edges, mask, strict=True)
                 if ok)


def used_degrees(network: Network, links: Sequence[tuple[int, int]]) -> dict[int, int]:
    """Degree of every member of ``network`` in the subgraph of ``links``."""
    deg = dict.fromkeys(network.members, 0)
    for a, b in links:
        deg[a] += 1
        deg[b] += 1
    return deg


def used_neighbours(network: Network, own_id: int, loss: LossModel, t: int,
                    rnd: int) -> tuple[int, ...]:
    """The neighbours whose round-``rnd`` value sensor ``own_id`` receives at step ``t``.

    Exactly the senders a node must wait for (ascending id); the others' messages are dropped.
    """
    return _neighbours_in(used_links(network, loss, t, rnd), own_id)


def _neighbours_in(links: Sequence[tuple[int, int]], i: int) -> tuple[int, ...]:
    return tuple(sorted({b for a, b in links if a == i} | {a for a, b in links if b == i}))


def metropolis_round(own_id: int, own: Array, neighbours: Sequence[tuple[int, Array]],
                     degrees: Mapping[int, int]) -> Array:
    """One consensus round with Metropolis weights on the links used.

    ``x_i <- x_i + sum_j w_ij (x_j - x_i)``, ``w_ij = 1 / (1 + max(d_i, d_j))``, the sum over
    the *used* neighbours in ascending id, accumulated left to right (as
    :func:`dsn_core.estimator.consensus_round`), so every implementation rounds identically.

    Parameters
    ----------
    own_id
        ``i``.
    own : (n,) array
        ``x_bar_{i,l-1}``.
    neighbours
        ``(j, x_bar_{j,l-1})`` for every neighbour ``j`` whose link is used this round (and
        only those), any order.
    degrees
        Degree of ``i`` and of every listed ``j`` in the subgraph of used links (every node can
        compute it: :func:`used_links`, :func:`used_degrees`).

    Returns
    -------
    (n,) array
        ``x_bar_{i,l}``.
    """
    d_i = degrees[own_id]
    acc = np.zeros_like(own)
    for j, xj in sorted(neighbours, key=lambda item: item[0]):
        w = 1.0 / (1 + max(d_i, degrees[j]))
        acc = acc + w * (xj - own)
    return own + acc


def lossy_consensus_round(own_id: int, own: Array,
                          received: Mapping[int, Array] | Sequence[tuple[int, Array]],
                          network: Network, loss: LossModel, t: int, rnd: int) -> Array:
    """Round ``rnd`` of step ``t`` for sensor ``own_id`` under ``loss`` (a sensor node's call).

    Parameters
    ----------
    own : (n,) array
        ``x_bar_{i,l-1}``.
    received
        The neighbours' ``x_bar_{j,l-1}`` that arrived, by id. Must hold every neighbour of
        :func:`used_neighbours`; values over dropped links, if present, are ignored.
    network, loss, t, rnd
        The task's graph, the loss model, the 1-based step and round.

    Raises
    ------
    LossModelError
        If the value of a neighbour whose link is used this round is missing.
    """
    links = used_links(network, loss, t, rnd)
    got = dict(received)
    nbrs = _neighbours_in(links, own_id)
    missing = [j for j in nbrs if j not in got]
    if missing:
        raise LossModelError('received', f'sensor {own_id}, step {t}, round {rnd}: no value '
                                         f'from used neighbour(s) {missing}')
    return metropolis_round(own_id, own, [(j, got[j]) for j in nbrs],
                            used_degrees(network, links))


def metropolis_matrices(network: Network, mask: BoolArray) -> Array:
    """Metropolis weight matrices of many drop patterns.

    Parameters
    ----------
    network
        Members index rows and columns (ascending id), links the last axis of ``mask``.
    mask : (..., E) bool array
        Used links (:func:`link_mask`).

    Returns
    -------
    (..., N, N) array
        ``W[a, b] = w_ab = 1 / (1 + max(d_a, d_b))`` on used links, ``W[a, a] = 1 - sum_b
        W[a, b]``, 0 elsewhere; symmetric and doubly stochastic, ``x <- W x`` is
        :func:`metropolis_round` at every member.
    """
    N = network.size
    pos = {i: k for k, i in enumerate(network.members)}
    ea, eb = _edge_arrays(network)
    ia = np.array([pos[int(a)] for a in ea], dtype=np.int64)
    ib = np.array([pos[int(b)] for b in eb], dtype=np.int64)
    used = np.asarray(mask, dtype=bool)
    batch = used.shape[:-1]
    W = np.zeros((*batch, N, N))
    if ia.size == 0:
        W[..., np.arange(N), np.arange(N)] = 1.0
        return W
    m = used.astype(np.float64)
    deg = np.zeros((*batch, N))
    for e in range(ia.size):
        deg[..., ia[e]] += m[..., e]
        deg[..., ib[e]] += m[..., e]
    w = m / (1.0 + np.maximum(deg[..., ia], deg[..., ib]))            # (..., E)
    W[..., ia, ib] = w
    W[..., ib, ia] = w
    W[..., np.arange(N), np.arange(N)] = 1.0 - W.sum(axis=-1)
    return W


def metropolis_equals_alpha(network: Network, *, atol: float = 1e-12) -> bool:
    """Whether the lossless Metropolis matrix is the configured ``I - alpha L`` (to ``atol``).

    True for a ``k``-regular graph with ``alpha = 1/(1+k)``; then a run with ``p = 0`` equals the
    no-loss run to rounding and the tight bound holds at ``p = 0``.
    """
    full = metropolis_matrices(network, np.ones(len(network.edges), dtype=bool))
    ref = np.eye(network.size) - network.alpha * network.laplacian
    return bool(np.allclose(full, ref, rtol=0.0, atol=atol))


def bounds_note(bounds: str, loss: LossModel | None) -> str | None:
    """The ``bounds_note`` of a run's summary: oracle caveat and/or the loss caveat."""
    notes = []
    if bounds == 'oracle':
        notes.append('oracle uses the true state: simulation only, never available on a '
                     'real robot')
    if loss is not None:
        if loss.probability > 0:
            notes.append(f'message loss p = {loss.probability:g}: {NOT_CERTIFIED_NOTE}')
        else:
            notes.append('Metropolis weights without drops: the bound holds only where they '
                         'equal I - alpha L (see metropolis_equals_alpha)')
    return '; '.join(notes) if notes else None
