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

from dataclasses import dataclass
import zlib

import numpy as np
from numpy.typing import NDArray

from dsn_core.scenario import NoiseSpec, Scenario

Array = NDArray[np.float64]


def stream(seed: int, name: str) -> np.random.Generator:
    """The generator of stream ``name`` for ``seed``."""
    key = zlib.crc32(name.encode('utf-8'))
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(key,))))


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


def process_noise(scenario: Scenario, seed: int, horizon: int) -> Array:
    """``w(t)`` for ``t = 1..horizon`` as an (horizon, n) array."""
    return draw(scenario.process_noise, stream(seed, 'process'), (horizon, scenario.n))


def measurement_noise(scenario: Scenario, seed: int, sensor_id: int, horizon: int) -> Array:
    """``v_i(t)`` of sensor ``sensor_id`` for ``t = 1..horizon`` as (horizon, M_i)."""
    M_i = scenario.sensors[sensor_id].C.shape[0]
    return draw(scenario.measurement_noise, stream(seed, f'measurement/{sensor_id}'),
                (horizon, M_i))


def initial_error(scenario: Scenario, seed: int, sensor_id: int) -> Array:
    """``x_hat_i(1) - x(1)`` of sensor ``sensor_id``."""
    return draw(scenario.initial_error, stream(seed, f'initial/{sensor_id}'), (scenario.n,))


def initial_estimate(scenario: Scenario, seed: int, sensor_id: int) -> Array:
    """``x_hat_i(1) = x(1) + e_i`` of sensor ``sensor_id``."""
    return scenario.x1 + initial_error(scenario, seed, sensor_id)


def draw_noise(scenario: Scenario, seed: int, *, horizon: int | None = None) -> NoiseTrace:
    """Every draw of a run with ``seed`` (for all sensors of the scenario)."""
    H = scenario.horizon if horizon is None else horizon
    ids = sorted(scenario.sensors)
    return NoiseTrace(
        w=process_noise(scenario, seed, H),
        v={i: measurement_noise(scenario, seed, i, H) for i in ids},
        e0={i: initial_error(scenario, seed, i) for i in ids})
