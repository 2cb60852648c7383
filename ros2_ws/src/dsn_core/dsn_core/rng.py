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
import functools
import zlib

import numpy as np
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


def _pcg64_states(seeds: Sequence[int], key: int) -> list[tuple[int, int]]:
    """``(state, inc)`` of ``PCG64(SeedSequence(seed, spawn_key=(key,)))`` for every seed in
    ``seeds`` (each ``0 <= seed < 2**128``, ``0 <= key < 2**32``), the seeds' SeedSequence
    hashes computed side by side: the same states as numpy's, bit for bit
    (``tests/test_core_sim.py`` compares them), without a SeedSequence object per seed.

    The entropy of a seed below 2^128 with a one-word spawn key is 5 words: the seed's four
    32-bit words (least significant first) and the key; 4 are hashed into the pool, every
    pool word is mixed with every other, then the key into each; the pool gives 8 output
    words, 4 uint64 ``s_hi, s_lo, i_hi, i_lo`` that seed PCG64 with state ``s`` and
    sequence ``i``.
    """
    big = [int(s) for s in seeds]
    ent = np.array([[(s >> (32 * w)) & 0xFFFFFFFF for w in range(_POOL)] + [key]
                    for s in big], dtype=np.uint32).T                    # (5, seeds)
    const = _INIT_A
    pool = []
    for w in range(_POOL):
        h, const = _hashmix(ent[w], const)
        pool.append(h)
    for src in range(_POOL):
        for dst in range(_POOL):
            if src != dst:
                h, const = _hashmix(pool[src], const)
                pool[dst] = _mix(pool[dst], h)
    for dst in range(_POOL):
        h, const = _hashmix(ent[_POOL], const)
        pool[dst] = _mix(pool[dst], h)
    const = _INIT_B
    words = []
    for w in range(8):
        h, const = _hashmix(pool[w % _POOL], const, _MULT_B)
        words.append(h)
    w64 = [words[2 * q].astype(np.uint64) | (words[2 * q + 1].astype(np.uint64) << np.uint64(32))
           for q in range(4)]
    out = []
    for s_hi, s_lo, i_hi, i_lo in zip(*(a.tolist() for a in w64), strict=True):
        inc = ((((i_hi << 64) | i_lo) << 1) | 1) & _MASK128
        state = inc                                        # step from 0: 0 * mult + inc
        state = (state + ((s_hi << 64) | s_lo)) & _MASK128
        state = (state * _PCG_MULT + inc) & _MASK128
        out.append((state, inc))
    return out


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


def draw_noise_runs(scenario: Scenario, seeds: Sequence[int], *,
                    horizon: int | None = None) -> Iterator[NoiseTrace]:
    """:func:`draw_noise` of each of ``seeds`` in turn: the same streams and numbers, their
    generators' states computed for all seeds at once (:func:`_pcg64_states`) and loaded
    into one reused generator, instead of a SeedSequence and a PCG64 built per stream.

    Seeds outside ``[0, 2**128)`` go through :func:`draw_noise` (which raises for negative
    seeds, as :func:`stream` does).
    """
    H = scenario.horizon if horizon is None else horizon
    if not all(0 <= s < 2 ** 128 for s in seeds):
        yield from (draw_noise(scenario, s, horizon=H) for s in seeds)
        return
    bg = np.random.PCG64(0)
    gen = np.random.Generator(bg)
    states: dict[str, list[tuple[int, int]]] = {}

    def loaded(j: int, name: str) -> np.random.Generator:
        if name not in states:
            states[name] = _pcg64_states(seeds, zlib.crc32(name.encode('utf-8')))
        state, inc = states[name][j]
        bg.state = {'bit_generator': 'PCG64', 'state': {'state': state, 'inc': inc},
                    'has_uint32': 0, 'uinteger': 0}
        return gen

    for j in range(len(seeds)):
        yield _trace(scenario, H, functools.partial(loaded, j))
