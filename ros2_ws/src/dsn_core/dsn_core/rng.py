"""Named random streams derived from the scenario seed (SPEC section 8).

Every random number of a run comes from one of these streams, each a
:class:`numpy.random.Generator` seeded by ``(seed, crc32(name))``:

``process``             ``w(t)``, one row of ``n`` per step, drawn for the whole horizon
``measurement/<id>``    ``v_i(t)`` of sensor ``id``, one row of ``M_i`` per step
``initial/<id>``        ``x_hat_i(1) - x(1)`` of sensor ``id``, one vector of ``n``

Because a stream depends only on the seed and its name, a distributed implementation (the plant
node draws ``w`` and every ``v_i``; each sensor node draws its own initial error) reproduces the
draws of the ROS-free simulator exactly, node by node.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any
import zlib

import numpy as np
from numpy.random.bit_generator import ISeedSequence
from numpy.typing import NDArray

from dsn_core.scenario import NoiseSpec, Scenario

Array = NDArray[np.float64]


def stream(seed: int, name: str) -> np.random.Generator:
    """The generator of stream ``name`` for ``seed``."""
    key = zlib.crc32(name.encode('utf-8'))
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(key,))))


# numpy's SeedSequence (numpy/random/bit_generator.pyx, stream-compatible across versions by
# NumPy's policy) and PCG64 seeding (pcg64.h), for :func:`_pcg64_states`.
_POOL = 4
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43b0d7e5, 0x931e8875, 0x8b51f9dd, 0x58f38ded
_MIX_L, _MIX_R = 0xca01f9dd, 0x4973f715
_PCG_MULT = (2549297995355413924 << 64) + 4865540595714422341
_MASK128 = (1 << 128) - 1


def _hashmix(value: NDArray[np.uint32], const: int,
             mult: int = _MULT_A) -> tuple[NDArray[np.uint32], int]:
    """SeedSequence's ``hashmix`` of ``value`` (element-wise, mod 2^32) and the next constant
    (``mult`` ``_MULT_B``: the same hash as ``generate_state`` draws the output words)."""
    value = value ^ np.uint32(const)
    const = (const * mult) & 0xFFFFFFFF
    value = value * np.uint32(const)
    return value ^ (value >> np.uint32(16)), const


def _mix(x: NDArray[np.uint32], y: NDArray[np.uint32]) -> NDArray[np.uint32]:
    r = np.uint32(_MIX_L) * x - np.uint32(_MIX_R) * y
    return r ^ (r >> np.uint32(16))


def _pcg64_words(seeds: Sequence[int], keys: Sequence[int]) -> NDArray[np.uint64]:
    """``SeedSequence(seed, spawn_key=(key,)).generate_state(4, np.uint64)`` for every key in
    ``keys`` and seed in ``seeds`` (each ``0 <= seed < 2**128``, ``0 <= key < 2**32``),
    (keys, seeds, 4): the words ``s_hi, s_lo, i_hi, i_lo`` that seed ``PCG64`` with state
    ``s`` and sequence ``i``. The hashes of all pairs are computed side by side, the same
    words as numpy's, bit for bit (``tests/test_core_sim.py`` compares them), without a
    SeedSequence object per stream.

    The entropy of a seed below 2^128 with a one-word spawn key is 5 words: the seed's four
    32-bit words (least significant first) and the key; 4 are hashed into the pool, every
    pool word is mixed with every other, then the key into each; the pool gives 8 output
    words, paired into the 4 uint64.
    """
    big = [int(s) for s in seeds]
    seed_words = np.array([[(s >> (32 * w)) & 0xFFFFFFFF for w in range(_POOL)] for s in big],
                          dtype=np.uint32).reshape(len(big), _POOL).T          # (4, seeds)
    key_words = np.array(list(keys), dtype=np.uint32)
    shape = (key_words.size, len(big))
    const = _INIT_A
    pool = []
    for w in range(_POOL):
        h, const = _hashmix(np.broadcast_to(seed_words[w], shape), const)
        pool.append(h)
    for src in range(_POOL):
        for dst in range(_POOL):
            if src != dst:
                h, const = _hashmix(pool[src], const)
                pool[dst] = _mix(pool[dst], h)
    for dst in range(_POOL):
        h, const = _hashmix(np.broadcast_to(key_words[:, None], shape), const)
        pool[dst] = _mix(pool[dst], h)
    const = _INIT_B
    words = []
    for w in range(8):
        h, const = _hashmix(pool[w % _POOL], const, _MULT_B)
        words.append(h)
    return np.stack([words[2 * q].astype(np.uint64)
                     | (words[2 * q + 1].astype(np.uint64) << np.uint64(32))
                     for q in range(4)], axis=-1)


def _pcg64_states(seeds: Sequence[int], key: int) -> list[tuple[int, int]]:
    """``(state, inc)`` of ``PCG64(SeedSequence(seed, spawn_key=(key,)))`` for every seed in
    ``seeds`` (ranges as :func:`_pcg64_words`): its words stepped as PCG64's seeding does
    (``pcg64_srandom_r``: state 0, one step, add ``s``, one step, with ``inc = 2 i + 1``)."""
    out = []
    for s_hi, s_lo, i_hi, i_lo in _pcg64_words(seeds, [key])[0].tolist():
        inc = ((((i_hi << 64) | i_lo) << 1) | 1) & _MASK128
        state = inc                                        # step from 0: 0 * mult + inc
        state = (state + ((s_hi << 64) | s_lo)) & _MASK128
        state = (state * _PCG_MULT + inc) & _MASK128
        out.append((state, inc))
    return out


class _Words(ISeedSequence):
    """A seed sequence that gives a PCG64 the words :func:`_pcg64_words` computed for it, so
    ``PCG64(_Words(words))`` is the generator of :func:`stream` (numpy's bit generators
    accept any :class:`~numpy.random.bit_generator.ISeedSequence`; PCG64 asks for 4 uint64)."""

    def __init__(self, words: NDArray[np.uint64]) -> None:
        self.words = words

    def generate_state(self, n_words: int,
                       dtype: Any = np.uint32) -> NDArray[np.uint32 | np.uint64]:
        if n_words != self.words.size or np.dtype(dtype) != self.words.dtype:
            msg = f'seeded for {self.words.size} uint64 words, asked {n_words} {dtype}'
            raise ValueError(msg)
        return self.words


def draw(spec: NoiseSpec, gen: np.random.Generator, shape: tuple[int, ...]) -> Array:
    """Draw an array of ``shape`` following ``spec`` (element-wise on ``[-a, a]``)."""
    a = spec.half_width
    if spec.distribution == 'uniform':
        return np.asarray(gen.uniform(-a, a, size=shape), dtype=np.float64)
    if spec.distribution == 'corner':
        return np.asarray(a * (2.0 * gen.integers(0, 2, size=shape) - 1.0), dtype=np.float64)
    return np.zeros(shape)


@dataclass(frozen=True)
class NoiseTrace:
    """All random draws of one run.

    Attributes
    ----------
    w : (H, n) array
        Process noise, ``w[k] = w(k + 1)``.
    v : dict id -> (H, M_i) array
        Measurement noise of each sensor, ``v[i][k] = v_i(k + 1)``.
    e0 : dict id -> (n,) array
        Initial estimation error ``x_hat_i(1) - x(1)`` of each sensor.
    """

    w: Array
    v: dict[int, Array]
    e0: dict[int, Array]


def _process(scenario: Scenario, gen: np.random.Generator, horizon: int) -> Array:
    return draw(scenario.process_noise, gen, (horizon, scenario.n))


def _measurement(scenario: Scenario, sensor_id: int, gen: np.random.Generator,
                 horizon: int) -> Array:
    return draw(scenario.measurement_noise, gen,
                (horizon, scenario.sensors[sensor_id].C.shape[0]))


def _initial(scenario: Scenario, sensor_id: int, gen: np.random.Generator) -> Array:
    return draw(scenario.initial_error, gen, (scenario.n,))


def process_noise(scenario: Scenario, seed: int, horizon: int) -> Array:
    """``w(t)`` for ``t = 1..horizon`` as an (horizon, n) array."""
    return _process(scenario, stream(seed, 'process'), horizon)


def measurement_noise(scenario: Scenario, seed: int, sensor_id: int, horizon: int) -> Array:
    """``v_i(t)`` of sensor ``sensor_id`` for ``t = 1..horizon`` as (horizon, M_i)."""
    return _measurement(scenario, sensor_id, stream(seed, f'measurement/{sensor_id}'), horizon)


def initial_error(scenario: Scenario, seed: int, sensor_id: int) -> Array:
    """``x_hat_i(1) - x(1)`` of sensor ``sensor_id``."""
    return _initial(scenario, sensor_id, stream(seed, f'initial/{sensor_id}'))


def initial_estimate(scenario: Scenario, seed: int, sensor_id: int) -> Array:
    """``x_hat_i(1) = x(1) + e_i`` of sensor ``sensor_id``."""
    return scenario.x1 + initial_error(scenario, seed, sensor_id)


def _trace(scenario: Scenario, horizon: int,
           gen: Callable[[str], np.random.Generator]) -> NoiseTrace:
    """Every draw of a run, stream ``name``'s generator given by ``gen(name)``."""
    ids = sorted(scenario.sensors)
    return NoiseTrace(
        w=_process(scenario, gen('process'), horizon),
        v={i: _measurement(scenario, i, gen(f'measurement/{i}'), horizon) for i in ids},
        e0={i: _initial(scenario, i, gen(f'initial/{i}')) for i in ids})


def draw_noise(scenario: Scenario, seed: int, *, horizon: int | None = None) -> NoiseTrace:
    """Every draw of a run with ``seed`` (for all sensors of the scenario)."""
    H = scenario.horizon if horizon is None else horizon
    return _trace(scenario, H, lambda name: stream(seed, name))


class RunStreams:
    """The named streams of the runs ``seeds``, drawn a block of rows at a time.

    Each stream's numbers are the ones of :func:`draw_noise` for the run's seed, whatever the
    blocks: a uniform value takes one 64-bit output of the stream's PCG64 generator, a
    ``corner`` value one 32-bit half (the unused half stays in the bit generator,
    ``has_uint32``/``uinteger``), so drawing rows ``0 .. a - 1`` and then ``a .. b - 1``
    from one generator gives the rows of one draw of ``0 .. b - 1`` (``tests/test_core_sim.py``
    checks it for odd blocks). Each stream of each run has its own generator, made when the
    stream is first drawn from the words of :func:`_pcg64_words`, computed for every stream
    and run at once (one small object per stream: cheaper than loading a state into a shared
    generator for each block).

    Seeds outside ``[0, 2**128)`` are seeded through :func:`stream` (which raises for
    negative seeds).
    """

    def __init__(self, scenario: Scenario, seeds: Sequence[int]) -> None:
        self.scenario = scenario
        self.seeds = [int(s) for s in seeds]
        sc = scenario
        ids = sorted(sc.sensors)
        # name -> (distribution, row width); a stream's generators are made on first draw.
        kinds = {'process': (sc.process_noise, sc.n)}
        kinds.update({f'measurement/{i}': (sc.measurement_noise, sc.sensors[i].C.shape[0])
                      for i in ids})
        kinds.update({f'initial/{i}': (sc.initial_error, sc.n) for i in ids})
        self._words: dict[str, NDArray[np.uint64]] | None = None
        if all(0 <= s < 2 ** 128 for s in self.seeds):
            words = _pcg64_words(self.seeds, [zlib.crc32(nm.encode('utf-8')) for nm in kinds])
            self._words = dict(zip(kinds, words, strict=True))
        self._streams = {nm: _Stream(nm, spec, width, [None] * len(self.seeds))
                         for nm, (spec, width) in kinds.items()}
        self._measurement = {i: self._streams[f'measurement/{i}'] for i in ids}
        self._initial = {i: self._streams[f'initial/{i}'] for i in ids}

    def _draw(self, st: _Stream, run: int, shape: tuple[int, ...]) -> Array:
        gen = st.gens[run]
        if gen is None:
            if self._words is None:
                gen = stream(self.seeds[run], st.name)
            else:
                words = _Words(self._words[st.name][run])
                gen = np.random.Generator(np.random.PCG64(words))  # type: ignore[arg-type]
            st.gens[run] = gen
        return draw(st.spec, gen, shape)

    def process(self, run: int, rows: int) -> Array:
        """The next ``rows`` rows of run ``run``'s ``w(t)``, (rows, n)."""
        st = self._streams['process']
        return self._draw(st, run, (rows, st.width))

    def measurement(self, run: int, sensor_id: int, rows: int) -> Array:
        """The next ``rows`` rows of run ``run``'s ``v_i(t)`` of ``sensor_id``, (rows, M_i)."""
        st = self._measurement[sensor_id]
        return self._draw(st, run, (rows, st.width))

    def initial(self, run: int, sensor_id: int) -> Array:
        """Run ``run``'s ``x_hat_i(1) - x(1)`` of ``sensor_id`` (its stream's only draw)."""
        st = self._initial[sensor_id]
        return self._draw(st, run, (st.width,))


@dataclass
class _Stream:
    """One named stream of every run: its distribution, row width and generators."""

    name: str
    spec: NoiseSpec
    width: int
    gens: list[np.random.Generator | None]


def draw_noise_runs(scenario: Scenario, seeds: Sequence[int], *,
                    horizon: int | None = None) -> Iterator[NoiseTrace]:
    """:func:`draw_noise` of each of ``seeds`` in turn: the same streams and numbers, drawn
    through :class:`RunStreams` (its generators seeded for all seeds at once, instead of a
    SeedSequence built per stream)."""
    H = scenario.horizon if horizon is None else horizon
    st = RunStreams(scenario, seeds)
    ids = sorted(scenario.sensors)
    for j in range(len(st.seeds)):
        yield NoiseTrace(w=st.process(j, H), v={i: st.measurement(j, i, H) for i in ids},
                         e0={i: st.initial(j, i) for i in ids})
