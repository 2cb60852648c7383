"""Receipt patterns: which consensus values arrived, and the partial rounds that use them.

SPEC section 5.6, ``docs/RELIABILITY.md``. Only the sensor-to-sensor consensus exchanges of
Algorithm 2 (SPEC section 4, step 3) can be late or lost; the plant's messages, the reporting
sensor's estimate and the robot's task message ``M`` are reliable.

Receipt masks
-------------
In round ``l`` (``1..L``) of step ``t`` (1-based) sensor ``i`` uses the neighbour values that
arrived, ``R_i(t, l)``: *directional* (``i`` receiving ``j`` says nothing about ``j`` receiving
``i``). A round's receipts are stored as one integer per member, its **mask**: bit ``k`` is set
iff the value of the ``k``-th neighbour of ``i`` in the task's graph (ascending id) arrived.
A step's masks are an ``(L, N)`` ``uint64`` array (members ascending). A
:class:`ReceiptPattern` gives them per step: :class:`LossModel` emulates i.i.d. loss from a
counter-based hash any node can evaluate, :class:`RecordedReceipts` replays the masks of a run
(what a real-time run records), :data:`ALL_RECEIVED` is lock-step (nothing lost).

The partial round
-----------------
The alpha-rule restricted to the received links (SPEC 5.6):

    ``x_{i,l} = x_{i,l-1} - alpha sum_{j in R_i(t,l), ascending id} (x_{i,l-1} - x_{j,l-1})``

is :func:`dsn_core.estimator.consensus_round` called with the received neighbours only, so with
nothing lost it *is* SPEC section 4's round, bit for bit, on every graph. As a matrix
``x <- W(t, l) x`` with ``w_ij = alpha`` for a received ``j``, ``w_ii = 1 - alpha |R_i|``: every
row sums to 1 (row-stochastic, generally not symmetric: the network average is not kept, and
it need not be), so ``1_N (x) x`` stays a fixed point and the error system of SPEC 5.2 keeps its
form with the realised product ``W_L(t) = W(t, L) ... W(t, 1)`` (:func:`step_matrices`). Where
``alpha d_i <= 1`` (every graph of the shipped scenarios) each ``W(t, l)`` is also
nonnegative, i.e. each partial round moves ``x_i`` to a convex combination of its own and the
received values. Stability of the error dynamics under every pattern is *not* claimed (a
sensor that hears nobody runs its share of the gain alone, and ``rho(A - G_i C_i) > 1`` on the
seed scenario); the certificate does not need it: it is computed from the realised matrices
(:class:`dsn_core.bounds.RealisedRecursion`), so a pattern that makes the errors grow makes the
bound grow, and the trigger waits.

The emulated stream
-------------------
``i`` receives ``j``'s round-``l`` value of step ``t`` iff

    ``receipt_uniform(seed, t, l, i, j) >= p``

independently over receivers, senders, rounds and steps (:func:`receipt_uniform`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
import math
from typing import Any, Protocol
import zlib

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dsn_core.errors import LossModelError
from dsn_core.scenario import Network

Array = NDArray[np.float64]
MaskArray = NDArray[np.uint64]

# splitmix64 (Steele, Lea, Flood 2014; Vigna's reference C): state increment and finaliser.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_MUL2 = np.uint64(0x94D049BB133111EB)
#: Domain tag xor-ed into the seed, so the receipt stream differs from any other use of it.
RECEIPT_TAG = zlib.crc32(b'dsn_nav/receipt')
_TAG = np.uint64(RECEIPT_TAG)
_TWO_M53 = 2.0 ** -53
SEED_LIMIT = 2 ** 63
#: Bits of one mask: a member may have at most this many neighbours.
MAX_DEGREE = 64

#: What every loss-run output says about the bound.
CERTIFIED_NOTE = ('the tight bound is certified for the realised receipt pattern (SPEC 5.6): '
                  'exact time-varying error system from the consensus matrices used, window '
                  'K; a step without a certificate never counts as inside the target')


class ReceiptPattern(Protocol):
    """Where the receipt masks of a run come from (emulated, recorded or lossless)."""

    def masks(self, network: Network, t: int) -> MaskArray | None:
        """The ``(L, N)`` masks of step ``t`` (1-based) over ``network``; ``None``: unknown."""


def full_masks(network: Network) -> MaskArray:
    """The ``(L, N)`` masks of a step where every value arrived."""
    deg = np.array([len(network.neighbours(i)) for i in network.members], dtype=np.uint64)
    full = np.where(deg >= 64, np.uint64(2 ** 64 - 1),
                    (np.uint64(1) << np.minimum(deg, np.uint64(63))) - np.uint64(1))
    return np.tile(full, (network.L, 1)).astype(np.uint64)


#: Networks whose derived arrays (:func:`_derived`) are kept.
_DERIVED_NETWORKS = 64
_derived_cache: dict[tuple[int, str], tuple[Network, Any]] = {}


def _derived(network: Network, kind: str) -> Any:
    """A read-only array derived from ``network`` alone (``'full'``: :func:`full_masks`,
    ``'slots'``: :func:`_slots`, ``'table'``: :func:`_table`), computed once per network
    object: the robot checks and converts a step's masks every step, and recomputing these was
    most of that cost. Keyed by identity (a network is immutable), for the last
    :data:`_DERIVED_NETWORKS` networks."""
    key = (id(network), kind)
    hit = _derived_cache.get(key)
    if hit is not None and hit[0] is network:
        return hit[1]
    if kind == 'full':
        value: Any = full_masks(network)
        value.flags.writeable = False
    elif kind == 'table':
        value = _table(network)
        for arr in (value.index, value.present, value.bits):
            arr.flags.writeable = False
    else:
        value = _slots(network)
        for arr in (value.recv, value.send, value.row, value.col, value.bit):
            arr.flags.writeable = False
    if len(_derived_cache) >= 2 * _DERIVED_NETWORKS:
        _derived_cache.pop(next(iter(_derived_cache)))
    _derived_cache[key] = (network, value)
    return value


@dataclass(frozen=True)
class AllReceived:
    """Lock-step: every value arrives (SPEC section 4 exactly)."""

    def masks(self, network: Network, t: int) -> MaskArray:
        """Full masks at every step."""
        return full_masks(network)


#: The lossless pattern.
ALL_RECEIVED = AllReceived()


@dataclass(frozen=True)
class LossModel:
    """Emulated loss: each directed receipt fails with probability ``probability``.

    Attributes
    ----------
    probability : float
        ``p`` in ``[0, 1)``: the probability that one value (one receiver, one sender, one
        round) does not arrive.
    seed : int
        Seed of the receipt stream of *one run*, in ``[0, 2^63)``. The command line and the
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

    def received(self, t: int, rnd: int, receiver: int, sender: int) -> bool:
        """Whether ``receiver`` gets ``sender``'s value of round ``rnd`` of step ``t``."""
        return bool(receipt_uniform(self.seed, t, rnd, receiver, sender) >= self.probability)

    def masks(self, network: Network, t: int) -> MaskArray:
        """The ``(L, N)`` masks of step ``t`` (:func:`emulated_masks` for one run)."""
        return emulated_masks(network, self.seed, t, self.probability)


class RecordedReceipts:
    """The masks of a run, by step (what a run records; :meth:`masks` replays them).

    Parameters
    ----------
    masks
        Step ``t`` (1-based) -> ``(L, N)`` masks over the network in force at ``t``. A step
        that is absent is *unknown* (:meth:`masks` returns ``None``): a run cannot be
        reproduced through it and the robot cannot certify any later step of the task.
        A step that survivors redid after a crash fault (:class:`~dsn_core.faults.Fault`)
        was computed over two networks: :meth:`record` with the network's name keeps the
        earlier attempt's masks too (its estimates drove the decisions before the fault), and
        :meth:`masks` answers by network.
    known
        Decision ``t`` -> the last step whose masks the robot had when it decided ``t``
        (``TriggerStatus.masks_through`` of a real-time run), for the decisions where that was
        not ``t - 1`` (the masks were late): :meth:`masks_known`.
    """

    def __init__(self, masks: Mapping[int, ArrayLike] | None = None,
                 known: Mapping[int, int] | None = None) -> None:
        self._masks: dict[int, MaskArray] = {}
        #: Step -> the name of the network its masks are over (None: not said).
        self._network: dict[int, str | None] = {}
        #: (step, network name) -> masks of an attempt that a redo superseded.
        self._superseded: dict[tuple[int, str], MaskArray] = {}
        for t, m in (masks or {}).items():
            self.record(int(t), m)
        self.known: dict[int, int] = {}
        for t, k in (known or {}).items():
            self.note_known(int(t), int(k))

    def note_known(self, t: int, through: int) -> None:
        """At decision ``t`` the robot knew the masks of the steps up to ``through`` only."""
        if through < t - 1:
            self.known[t] = through
        else:
            self.known.pop(t, None)

    def masks_known(self, t: int) -> int:
        """The last step whose masks the robot knew when it decided step ``t``: ``t - 1``
        unless recorded otherwise."""
        return self.known.get(t, t - 1)

    def record(self, t: int, masks: ArrayLike, network: str | None = None) -> None:
        """Store the masks of step ``t`` (validated: non-negative integers, 2-d), over the
        network named ``network`` if given. Masks of step ``t`` over another named network
        are kept as a superseded attempt (a redo after a fault records the redo last)."""
        arr = np.asarray(masks)
        if arr.ndim != 2 or arr.dtype.kind not in 'iu' or (arr.size and
                                                           int(arr.min()) < 0):
            raise LossModelError('masks', f'step {t}: expected a 2-d array of non-negative '
                                          f'integers, got shape {arr.shape} dtype {arr.dtype}')
        old = self._network.get(t)
        if network is not None and old is not None and old != network:
            self._superseded[(t, old)] = self._masks[t]
        self._masks[t] = arr.astype(np.uint64)
        self._network[t] = network

    def masks(self, network: Network, t: int) -> MaskArray | None:
        """The recorded masks of step ``t`` over ``network``, checked against it; ``None``:
        unknown."""
        m = self._masks.get(t)
        name = self._network.get(t)
        if m is not None and name is not None and name != network.name:
            m = self._superseded.get((t, network.name))
        if m is not None:
            check_masks(network, m, t)
        return m

    def steps(self) -> list[int]:
        """The recorded steps, ascending (each with its last masks: :meth:`__iter__`)."""
        return sorted(self._masks)

    def __iter__(self) -> Iterator[tuple[int, MaskArray]]:
        return ((t, self._masks[t]) for t in self.steps())

    def __len__(self) -> int:
        return len(self._masks)

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """``{'t': (S,), 'masks': (S, L_max, N_max)}`` (zero-padded), ``shape``, ``network``
        (the name, '' if not said) and ``known_*`` for an ``.npz`` file; a step's superseded
        attempts come before its last masks."""
        # By step; within a step the superseded attempts (by name), then the last masks.
        rows = sorted([(t, 0, name, m) for (t, name), m in self._superseded.items()]
                      + [(t, 1, self._network[t] or '', m) for t, m in self._masks.items()],
                      key=lambda r: r[:3])
        Lm = max((r[3].shape[0] for r in rows), default=0)
        Nm = max((r[3].shape[1] for r in rows), default=0)
        out = np.zeros((len(rows), Lm, Nm), dtype=np.uint64)
        shape = np.zeros((len(rows), 2), dtype=np.int64)
        for k, (_, _, _, m) in enumerate(rows):
            out[k, :m.shape[0], :m.shape[1]] = m
            shape[k] = m.shape
        kt = sorted(self.known)
        return {'t': np.array([r[0] for r in rows], dtype=np.int64), 'masks': out,
                'shape': shape, 'network': np.array([r[2] for r in rows], dtype=np.str_),
                'known_t': np.array(kt, dtype=np.int64),
                'known_through': np.array([self.known[t] for t in kt], dtype=np.int64)}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[Any]]) -> RecordedReceipts:
        """The inverse of :meth:`to_arrays` (files without ``known_*`` have no late masks,
        without ``network`` no superseded attempts)."""
        rec = cls()
        names = (arrays['network'] if 'network' in arrays
                 else np.full(len(arrays['t']), '', dtype=np.str_))
        for t, m, (L, N), name in zip(arrays['t'], arrays['masks'], arrays['shape'], names,
                                      strict=True):
            rec.record(int(t), m[:int(L), :int(N)], str(name) or None)
        if 'known_t' in arrays:
            for t, k in zip(arrays['known_t'], arrays['known_through'], strict=True):
                rec.note_known(int(t), int(k))
        return rec


def check_masks(network: Network, masks: MaskArray, t: int) -> None:
    """Raise :class:`LossModelError` unless ``masks`` fits ``network``: ``(L, N)``, no bit at
    or above a member's degree."""
    if masks.shape != (network.L, network.size):
        raise LossModelError('masks', f'step {t}: shape {masks.shape}, network '
                                      f'{network.name!r} needs (L, N) = '
                                      f'{(network.L, network.size)}')
    if np.any(masks & ~_derived(network, 'full')):
        raise LossModelError('masks', f"step {t}: a bit beyond a member's degree in network "
                                      f'{network.name!r}')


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


def receipt_uniform(seed: ArrayLike, t: ArrayLike, rnd: ArrayLike, receiver: ArrayLike,
                    sender: ArrayLike) -> Any:
    """The uniform number in ``[0, 1)`` deciding whether ``receiver`` gets ``sender``'s value.

    A counter-based hash: with ``mix`` the splitmix64 output function
    (``z += 0x9E3779B97F4A7C15; z = (z ^ z>>30) * 0xBF58476D1CE4E5B9;
    z = (z ^ z>>27) * 0x94D049BB133111EB; z ^= z>>31``, all modulo 2^64),

        ``h = mix(seed ^ RECEIPT_TAG); h = mix(h ^ t); h = mix(h ^ rnd);``
        ``h = mix(h ^ receiver); h = mix(h ^ sender); u = (h >> 11) * 2^-53``

    ``RECEIPT_TAG = crc32(b'dsn_nav/receipt')``. Directional (``receiver, sender`` is not
    ``sender, receiver``); depends on nothing but its arguments, so every node, in any order,
    computes the same ``u``. A few lines in any language reproduce it bit for bit.

    Parameters
    ----------
    seed, t, rnd, receiver, sender
        Non-negative integers or integer arrays, broadcast together: the loss seed of the run,
        the 1-based step, the 1-based consensus round and the two sensor ids.

    Returns
    -------
    float or ndarray of float64
        A Python float if every argument is a scalar, else an array of the broadcast shape.
        Element ``k`` of a vectorised call equals the scalar call on element ``k``'s arguments,
        exactly (the scalar path runs the same uint64 array code on 1-element arrays).
    """
    scalar = all(np.ndim(v) == 0 for v in (seed, t, rnd, receiver, sender))
    s_, t_, l_, a_, b_ = np.broadcast_arrays(
        _as_u64('seed', seed), _as_u64('t', t), _as_u64('rnd', rnd),
        _as_u64('receiver', receiver), _as_u64('sender', sender))
    h = _mix(s_ ^ _TAG)
    for v in (t_, l_, a_, b_):
        h = _mix(h ^ v)
    u = (h >> np.uint64(11)).astype(np.float64) * _TWO_M53
    if scalar:
        return float(u.reshape(-1)[0])
    return u


@dataclass(frozen=True)
class _Slots:
    """Every (member, neighbour) slot of a network: receiver/sender ids, member positions,
    bit numbers, in member order then neighbour order."""

    recv: NDArray[np.int64]
    send: NDArray[np.int64]
    row: NDArray[np.int64]
    col: NDArray[np.int64]
    bit: NDArray[np.uint64]


def _slots(network: Network) -> _Slots:
    pos = {i: k for k, i in enumerate(network.members)}
    recv, send, row, col, bit = [], [], [], [], []
    for i in network.members:
        nb = network.neighbours(i)
        if len(nb) > MAX_DEGREE:
            raise LossModelError('network', f'sensor {i} has {len(nb)} neighbours; masks hold '
                                            f'at most {MAX_DEGREE}')
        for k, j in enumerate(nb):
            recv.append(i)
            send.append(j)
            row.append(pos[i])
            col.append(pos[j])
            bit.append(k)
    return _Slots(np.array(recv, dtype=np.int64), np.array(send, dtype=np.int64),
                  np.array(row, dtype=np.int64), np.array(col, dtype=np.int64),
                  np.array(bit, dtype=np.uint64))


@dataclass(frozen=True)
class _Table:
    """Each member's neighbours as slots: ``index[k, a]`` is the position of the ``k``-th
    neighbour (ascending id) of member ``a`` (``a`` itself past its degree), ``present[k, a]``
    whether ``a`` has a ``k``-th neighbour, ``bits[k] = k``."""

    index: NDArray[np.intp]
    present: NDArray[np.bool_]
    bits: NDArray[np.uint64]
    regular: bool


def _table(network: Network) -> _Table:
    sl: _Slots = _derived(network, 'slots')
    N = network.size
    D = int(sl.bit.max()) + 1 if sl.bit.size else 0
    index = np.repeat(np.arange(N, dtype=np.intp)[None, :], D, axis=0)
    present = np.zeros((D, N), dtype=bool)
    k = sl.bit.astype(np.intp)
    index[k, sl.row] = sl.col
    present[k, sl.row] = True
    return _Table(index, present, np.arange(D, dtype=np.uint64)[:, None], bool(present.all()))


def round_slots(network: Network, masks: MaskArray | None
                ) -> tuple[NDArray[np.intp], Sequence[NDArray[np.bool_] | None]]:
    """The slots of :func:`dsn_core.estimator.network_round` for one step of ``network``.

    Returns ``index`` (``(D, N)``: the member positions of each member's neighbours, ascending
    id, ``D`` the largest degree) and, per round ``l``, its ``heard`` (``(D, N)``: whether the
    round uses slot ``k`` of member ``a``: a neighbour whose bit is set in the step's masks,
    every neighbour when ``masks`` is ``None``), or ``None`` when the round uses every slot (a
    regular graph with nothing lost): the lock-step rounds then skip the selection.
    """
    tab: _Table = _derived(network, 'table')
    if masks is None:
        return tab.index, (None if tab.regular else tab.present,) * network.L
    if tab.regular and np.array_equal(masks, _derived(network, 'full')):
        return tab.index, (None,) * network.L
    got = (np.asarray(masks, dtype=np.uint64)[:, None, :] >> tab.bits) & np.uint64(1)
    return tab.index, list(got.astype(bool) & tab.present)


def emulated_masks(network: Network, seeds: ArrayLike, t: int, probability: float) -> MaskArray:
    """The masks of step ``t`` under i.i.d. loss, for one or many runs.

    Parameters
    ----------
    network
        The network in force at ``t``.
    seeds : int or (R,) array of int
        The loss seed of every run.
    t
        1-based step.
    probability
        ``p``.

    Returns
    -------
    (L, N) or (R, L, N) uint64 array
        Bit ``k`` of entry ``[l-1, a]`` is set iff ``receipt_uniform(seed, t, l, i_a, j_k)
        >= p`` (``i_a`` the ``a``-th member, ``j_k`` its ``k``-th neighbour).
    """
    sl = _slots(network)
    s = np.asarray(seeds)
    lead = () if s.ndim == 0 else (s.shape[0],)
    out = np.zeros((*lead, network.L, network.size), dtype=np.uint64)
    if sl.recv.size == 0:
        return out
    rnd = np.arange(1, network.L + 1)
    ss = s if s.ndim == 0 else s[:, None, None]
    u = receipt_uniform(ss, t, rnd[:, None], sl.recv[None, :], sl.send[None, :])
    got = np.asarray(u >= probability)                        # (..., L, slots)
    vals = got.astype(np.uint64) << sl.bit
    for k in range(sl.recv.size):
        out[..., sl.row[k]] |= vals[..., k]
    return out


def received_neighbours(network: Network, i: int, mask: int) -> tuple[int, ...]:
    """The neighbours of ``i`` whose bit is set in ``mask`` (ascending id)."""
    return tuple(j for k, j in enumerate(network.neighbours(i)) if (int(mask) >> k) & 1)


def mask_of(network: Network, i: int, received: Iterable[int]) -> int:
    """The mask of ``i`` that says exactly the neighbours ``received`` arrived."""
    got = set(received)
    return sum(1 << k for k, j in enumerate(network.neighbours(i)) if j in got)


def round_matrices(network: Network, masks: ArrayLike) -> Array:
    """The partial-round matrices ``W(t, l)`` of many masks.

    Parameters
    ----------
    network
        Members index rows and columns (ascending id).
    masks : (..., N) uint64 array
        One round's masks per member.

    Returns
    -------
    (..., N, N) array
        ``W[a, b] = alpha`` if member ``a`` received member ``b``, ``W[a, a] = 1 - alpha
        |R_a|``, 0 elsewhere: row-stochastic; ``x <- W x`` is the alpha-rule over the
        received links (:func:`dsn_core.estimator.consensus_round`) up to rounding.
    """
    m = np.asarray(masks, dtype=np.uint64)
    sl: _Slots = _derived(network, 'slots')
    N = network.size
    W = np.zeros((*m.shape[:-1], N, N))
    if sl.recv.size:
        got = ((m[..., sl.row] >> sl.bit) & np.uint64(1)).astype(np.float64)   # (..., slots)
        W[..., sl.row, sl.col] = network.alpha * got
    W[..., np.arange(N), np.arange(N)] = 1.0 - W.sum(axis=-1)
    return W


def step_product(W: Array) -> Array:
    """``W_L = W_L ... W_1`` of a step's round matrices (..., L, N, N): (..., N, N)."""
    out = W[..., 0, :, :]
    for rnd in range(1, W.shape[-3]):
        out = W[..., rnd, :, :] @ out
    return out


def step_matrices(network: Network, masks: ArrayLike) -> Array:
    """``W_L(t) = W(t, L) ... W(t, 1)`` of one step's ``(..., L, N)`` masks: ``(..., N, N)``."""
    return step_product(round_matrices(network, masks))


def lost_any(network: Network, masks: ArrayLike) -> NDArray[np.bool_]:
    """Whether a step's ``(..., L, N)`` masks miss any value (``(...)`` bool)."""
    m = np.asarray(masks, dtype=np.uint64)
    return np.asarray(np.any(m != _derived(network, 'full'), axis=(-2, -1)))


def mask_bytes(network: Network) -> int:
    """Bytes of one step's masks packed as bits: ``ceil(L sum_i d_i / 8)``."""
    bits = network.L * sum(len(network.neighbours(i)) for i in network.members)
    return (bits + 7) // 8


def bounds_note(bounds: str, receipts: object | None) -> str | None:
    """The ``bounds_note`` of a run's summary: oracle caveat and/or the receipt note."""
    notes = []
    if bounds == 'oracle':
        notes.append('oracle uses the true state: simulation only, never available on a '
                     'real robot')
    if isinstance(receipts, LossModel):
        notes.append(f'message loss p = {receipts.probability:g}: {CERTIFIED_NOTE}')
    elif receipts is not None and not isinstance(receipts, AllReceived):
        notes.append(f'recorded receipt pattern: {CERTIFIED_NOTE}')
    if bounds == 'paper' and receipts is not None:
        notes.append('the paper bound mode assumes lossless consensus and is not certified '
                     'under loss')
    return '; '.join(notes) if notes else None
