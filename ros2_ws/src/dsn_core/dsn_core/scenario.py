"""Scenario files: loading, validation and the derived quantities (SPEC sections 1, 2 and 6).

A scenario is a YAML file; see ``scenarios/paper.yaml`` for a commented example of every key.
:func:`load_scenario` validates everything and raises :class:`~dsn_core.errors.ScenarioError`
naming the file and the field for every violation; the returned :class:`Scenario` holds the
designed gains, so every consumer (simulator, nodes, bounds) uses the very same numbers.

Sensor ids are the integers of the file (1-based in the seed scenario); tasks are numbered
``1..d`` as in the paper; time ``t`` is 1-based.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import copy
from dataclasses import dataclass, field, replace
import functools
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
import yaml

from dsn_core import design
from dsn_core.errors import DesignError, ScenarioError
from dsn_core.reference import dynamics_residual, equilibrium_residual, Reference, spline_reference

Array = NDArray[np.float64]

#: Relative tolerance of the reference checks (dynamics, end points, equilibrium).
REFERENCE_TOL = 1e-9
DISTRIBUTIONS = ('uniform', 'corner', 'zero')
DWELL_MODES = ('consecutive', 'cumulative')


@dataclass(frozen=True)
class NoiseSpec:
    """How one noise source is drawn: element-wise ``distribution`` on ``[-a, a]``.

    ``uniform``: i.i.d. uniform; ``corner``: each element ``+a`` or ``-a`` with probability 1/2
    (noise at its bound); ``zero``: no noise.
    """

    distribution: str
    half_width: float


@dataclass(frozen=True)
class Sensor:
    """Sensor ``id`` with measurement matrix ``C`` (M_i x n)."""

    id: int
    C: Array


@dataclass(frozen=True)
class Network:
    """A distributed sensor network with its designed observer gains.

    ``members`` are in ascending id order; every per-member array follows that order.
    """

    name: str
    members: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]
    reporting: int
    L: int
    alpha: float
    laplacian: Array
    spectrum: design.GraphSpectrum
    lambda_c: float
    gains: Mapping[int, Array]
    observer_poles_requested: tuple[float, ...] | None
    observer_poles_achieved: NDArray[np.complex128]

    @property
    def size(self) -> int:
        """Number of members ``N``."""
        return len(self.members)

    def neighbours(self, i: int) -> tuple[int, ...]:
        """Neighbours of member ``i`` in ascending id order (``()`` for a non-member)."""
        return self._adjacency.get(i, ())

    @functools.cached_property
    def _adjacency(self) -> dict[int, tuple[int, ...]]:
        # Made once (a sensor asks at every step); ids that are in no edge have none.
        out: dict[int, set[int]] = {}
        for a, b in self.edges:
            out.setdefault(a, set()).add(b)
            out.setdefault(b, set()).add(a)
        return {i: tuple(sorted(js)) for i, js in out.items()}

    def index(self, i: int) -> int:
        """Position of member ``i`` in ``members``."""
        return self.members.index(i)


@dataclass(frozen=True)
class Task:
    """Task ``index`` (1-based): reach ``||D x - center|| <= radius`` for ``dwell`` steps."""

    index: int
    network: Network
    D: Array
    center: Array
    radius: float
    dwell: int
    reference: Reference


@dataclass(frozen=True)
class Scenario:
    """A validated scenario with every derived quantity (gains, spectra, references)."""

    name: str
    source: str
    raw: Mapping[str, Any]
    A: Array
    B: Array
    dt: float
    x1: Array
    sensors: Mapping[int, Sensor]
    networks: Mapping[str, Network]
    tasks: tuple[Task, ...]
    K: Array
    controller_poles_requested: tuple[float, ...] | None
    controller_poles_achieved: NDArray[np.complex128]
    start_position: Array
    q_w: float
    q_v: float
    q_x: float
    q_r: float
    process_noise: NoiseSpec
    measurement_noise: NoiseSpec
    initial_error: NoiseSpec
    horizon: int
    dwell_mode: str
    seed: int
    sensor_ids: tuple[int, ...] = field(default=())

    @property
    def n(self) -> int:
        """State dimension."""
        return int(self.A.shape[0])

    @property
    def p(self) -> int:
        """Input dimension."""
        return int(self.B.shape[1])

    @property
    def max_rounds(self) -> int:
        """The largest ``L`` of the tasks' networks: the most receipt masks a step carries."""
        return max(t.network.L for t in self.tasks)

    def task(self, eta: int) -> Task:
        """Task ``eta`` (1-based)."""
        return self.tasks[eta - 1]

    def to_yaml(self) -> str:
        """The scenario as YAML text (the validated input, not the derived quantities)."""
        return yaml.safe_dump(dict(self.raw), sort_keys=False)


# --------------------------------------------------------------------------------------
# Reading helpers: every one raises ScenarioError naming the field.


class _Reader:
    """Reads typed values out of nested dictionaries, naming the field on every error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, problem: str) -> ScenarioError:
        return ScenarioError(where, problem, source=self.source)

    def mapping(self, value: Any, where: str, *, required: Sequence[str],
                optional: Sequence[str] = ()) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(where, f'must be a mapping, got {type(value).__name__}')
        unknown = sorted(set(value) - set(required) - set(optional), key=str)
        if unknown:
            allowed = ', '.join(list(required) + list(optional))
            raise self.fail(where, f'unknown key(s) {unknown} (allowed: {allowed})')
        missing = [k for k in required if k not in value]
        if missing:
            raise self.fail(where, f'missing key(s) {missing}')
        return value

    def number(self, value: Any, where: str, *, positive: bool = False,
               nonneg: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f'must be a number, got {value!r}')
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(where, f'must be finite, got {value!r}')
        if positive and x <= 0:
            raise self.fail(where, f'must be > 0, got {value!r}')
        if nonneg and x < 0:
            raise self.fail(where, f'must be >= 0, got {value!r}')
        return x

    def integer(self, value: Any, where: str, *, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f'must be an integer, got {value!r}')
        if minimum is not None and value < minimum:
            raise self.fail(where, f'must be >= {minimum}, got {value!r}')
        return int(value)

    def string(self, value: Any, where: str, *, choices: Sequence[str] | None = None) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f'must be a string, got {value!r}')
        if choices is not None and value not in choices:
            raise self.fail(where, f'must be one of {list(choices)}, got {value!r}')
        return value

    def array(self, value: Any, where: str, *, ndim: int,
              shape: tuple[int | None, ...] | None = None) -> Array:
        if isinstance(value, (str, bytes, bool)) or value is None:
            raise self.fail(where, f'must be a {ndim}-d array of numbers, got {value!r}')
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(where, f'must be a {ndim}-d array of numbers') from None
        if arr.ndim != ndim or arr.size == 0:
            raise self.fail(where, f'must be a non-empty {ndim}-d array, got shape {arr.shape}')
        if not np.all(np.isfinite(arr)):
            raise self.fail(where, 'must contain only finite numbers (no NaN/Inf)')
        if shape is not None:
            for k, (got, want) in enumerate(zip(arr.shape, shape, strict=True)):
                if want is not None and got != want:
                    raise self.fail(where, f'has shape {arr.shape}, expected '
                                           f'{tuple("*" if s is None else s for s in shape)}'
                                           f' (dimension {k})')
        return arr

    def poles(self, value: Any, where: str, n: int) -> tuple[float, ...]:
        arr = self.array(value, where, ndim=1, shape=(n,))
        if np.any(np.abs(arr) >= 1.0):
            raise self.fail(where, f'poles must lie strictly inside the unit circle, got '
                                   f'{arr.tolist()}')
        return tuple(float(p) for p in arr)


def _noise(rd: _Reader, value: Any, where: str) -> NoiseSpec:
    m = rd.mapping(value, where, required=('distribution', 'half_width'))
    dist = rd.string(m['distribution'], f'{where}.distribution', choices=DISTRIBUTIONS)
    return NoiseSpec(dist, rd.number(m['half_width'], f'{where}.half_width', nonneg=True))


def with_noise(scenario: Scenario, distribution: str) -> Scenario:
    """``scenario`` with all three noise sources (``process``, ``measurement``,
    ``initial_error``) drawn from ``distribution`` (one of :data:`DISTRIBUTIONS`), their
    half-widths unchanged; ``corner`` puts every element at its bound. ``raw`` says so too.
    """
    if distribution not in DISTRIBUTIONS:
        raise ScenarioError('noise', f'distribution must be one of {list(DISTRIBUTIONS)}, '
                            f'got {distribution!r}')
    raw = copy.deepcopy(dict(scenario.raw))
    for key in ('process', 'measurement', 'initial_error'):
        raw['noise'][key]['distribution'] = distribution
    return replace(scenario, raw=raw,
                   process_noise=replace(scenario.process_noise, distribution=distribution),
                   measurement_noise=replace(scenario.measurement_noise,
                                             distribution=distribution),
                   initial_error=replace(scenario.initial_error, distribution=distribution))


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and design a scenario YAML file.

    Raises
    ------
    ScenarioError
        Naming the file and the field, for any malformed or inconsistent input.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding='utf-8')
    except OSError as exc:
        raise ScenarioError('<file>', f'cannot read: {exc.strerror}', source=str(p)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f'line {mark.line + 1}' if mark is not None else '<yaml>'
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ScenarioError(where, f'malformed YAML: {problem}', source=str(p)) from None
    return scenario_from_dict(data, source=str(p))


def scenario_from_yaml(text: str, *, source: str = '<string>') -> Scenario:
    """Like :func:`load_scenario` but from YAML text (e.g. the copy stored in a bag)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError('<yaml>', f'malformed YAML: {exc}', source=source) from None
    return scenario_from_dict(data, source=source)


TOP_KEYS = ('name', 'plant', 'sensors', 'networks', 'controller', 'start', 'tasks', 'noise',
            'bounds')
TOP_OPTIONAL = ('description', 'seed', 'horizon', 'trigger')


def scenario_from_dict(data: Any, *, source: str = '<dict>') -> Scenario:
    """Validate a scenario given as a (YAML-like) dictionary; see :func:`load_scenario`.

    Warns (:class:`~dsn_core.errors.UnstableErrorSystemWarning`, once per network) when a task
    network's error system is unstable at its configured ``L``: such a scenario is valid, but
    its estimates diverge (:func:`dsn_core.stability.warn_if_unstable`).
    """
    try:
        sc = _build(data, source)
    except ScenarioError as exc:
        if exc.source is None:      # raised by a design helper that does not know the file
            raise type(exc)(exc.field, exc.problem, source=source) from None
        raise
    # Imported here: dsn_core.stability builds on dsn_core.bounds, which imports this module.
    from dsn_core.stability import warn_if_unstable
    warn_if_unstable(sc, stacklevel=2)
    return sc


def _build(data: Any, source: str) -> Scenario:
    rd = _Reader(source)
    top = rd.mapping(data, '<top>', required=TOP_KEYS, optional=TOP_OPTIONAL)
    raw = copy.deepcopy(dict(top))
    name = rd.string(top['name'], 'name')

    # Plant -------------------------------------------------------------------------------
    plant = rd.mapping(top['plant'], 'plant', required=('A', 'B', 'x1'),
                       optional=('dt', 'position_index', 'velocity_index'))
    A = rd.array(plant['A'], 'plant.A', ndim=2)
    n = A.shape[0]
    if A.shape != (n, n):
        raise rd.fail('plant.A', f'must be square, got shape {A.shape}')
    B = rd.array(plant['B'], 'plant.B', ndim=2, shape=(n, None))
    x1 = rd.array(plant['x1'], 'plant.x1', ndim=1, shape=(n,))
    dt = rd.number(plant.get('dt', 1.0), 'plant.dt', positive=True)
    pos_index = _index_list(rd, plant.get('position_index'), 'plant.position_index', n)
    vel_index = _index_list(rd, plant.get('velocity_index'), 'plant.velocity_index', n)

    # Sensors -----------------------------------------------------------------------------
    sens_raw = top['sensors']
    if not isinstance(sens_raw, list) or not sens_raw:
        raise rd.fail('sensors', 'must be a non-empty list')
    sensors: dict[int, Sensor] = {}
    for k, s in enumerate(sens_raw):
        where = f'sensors[{k}]'
        sm = rd.mapping(s, where, required=('id', 'C'))
        sid = rd.integer(sm['id'], f'{where}.id', minimum=0)
        if sid in sensors:
            raise rd.fail(f'{where}.id', f'duplicate sensor id {sid}')
        C = rd.array(sm['C'], f'{where}.C', ndim=2, shape=(None, n))
        sensors[sid] = Sensor(sid, C)

    # Controller --------------------------------------------------------------------------
    ctrl = rd.mapping(top['controller'], 'controller', required=(), optional=('poles', 'K'))
    if ('poles' in ctrl) == ('K' in ctrl):
        raise rd.fail('controller', 'give exactly one of "poles" or "K"')
    ctrl_poles: tuple[float, ...] | None = None
    if 'poles' in ctrl:
        ctrl_poles = rd.poles(ctrl['poles'], 'controller.poles', n)
        K = design.place_state_feedback(A, B, ctrl_poles, field='controller.poles')
    else:
        K = rd.array(ctrl['K'], 'controller.K', ndim=2, shape=(B.shape[1], n))
    ctrl_achieved = np.asarray(np.linalg.eigvals(A + B @ K), dtype=complex)
    if not design.is_schur(A + B @ K):
        raise rd.fail('controller', f'A + B K is not Schur stable (spectral radius '
                                    f'{design.spectral_radius(A + B @ K):.6g})')

    # Networks ----------------------------------------------------------------------------
    nets_raw = top['networks']
    if not isinstance(nets_raw, list) or not nets_raw:
        raise rd.fail('networks', 'must be a non-empty list')
    networks: dict[str, Network] = {}
    for k, nr in enumerate(nets_raw):
        net = _network(rd, nr, f'networks[{k}]', A, sensors)
        if net.name in networks:
            raise rd.fail(f'networks[{k}].name', f'duplicate network name {net.name!r}')
        networks[net.name] = net

    # Noise and bounds --------------------------------------------------------------------
    noise = rd.mapping(top['noise'], 'noise',
                       required=('process', 'measurement', 'initial_error'))
    process_noise = _noise(rd, noise['process'], 'noise.process')
    measurement_noise = _noise(rd, noise['measurement'], 'noise.measurement')
    initial_error = _noise(rd, noise['initial_error'], 'noise.initial_error')
    bnd = rd.mapping(top['bounds'], 'bounds', required=('q_w', 'q_v', 'q_x', 'q_r'))
    q_w = rd.number(bnd['q_w'], 'bounds.q_w', nonneg=True)
    q_v = rd.number(bnd['q_v'], 'bounds.q_v', nonneg=True)
    q_x = rd.number(bnd['q_x'], 'bounds.q_x', nonneg=True)

    # Start and tasks ---------------------------------------------------------------------
    start = rd.mapping(top['start'], 'start', required=('position',))
    tasks_raw = top['tasks']
    if not isinstance(tasks_raw, list) or not tasks_raw:
        raise rd.fail('tasks', 'must be a non-empty list')
    first_D = _task_D(rd, tasks_raw[0], 'tasks[0]', n)
    c0 = rd.array(start['position'], 'start.position', ndim=1, shape=(first_D.shape[0],))
    tasks: list[Task] = []
    prev_center = c0
    for k, tr in enumerate(tasks_raw):
        task = _task(rd, tr, f'tasks[{k}]', k + 1, A, B, networks, prev_center,
                     pos_index, vel_index)
        tasks.append(task)
        prev_center = task.center

    r01 = tasks[0].reference.r[0]
    if bnd['q_r'] == 'auto':
        q_r = float(np.linalg.norm(x1 - r01))
    else:
        q_r = rd.number(bnd['q_r'], 'bounds.q_r', nonneg=True)

    seed = rd.integer(top.get('seed', 1), 'seed', minimum=0)
    horizon = rd.integer(top.get('horizon', 5000), 'horizon', minimum=1)
    trig = rd.mapping(top.get('trigger', {}), 'trigger', required=(), optional=('dwell_mode',))
    dwell_mode = rd.string(trig.get('dwell_mode', 'consecutive'), 'trigger.dwell_mode',
                           choices=DWELL_MODES)
    used = {t.network.name for t in tasks}
    active_ids = sorted({i for nm in used for i in networks[nm].members})
    return Scenario(
        name=name, source=source, raw=raw, A=A, B=B, dt=dt, x1=x1, sensors=sensors,
        networks=networks, tasks=tuple(tasks), K=K, controller_poles_requested=ctrl_poles,
        controller_poles_achieved=ctrl_achieved, start_position=c0, q_w=q_w, q_v=q_v,
        q_x=q_x, q_r=q_r, process_noise=process_noise, measurement_noise=measurement_noise,
        initial_error=initial_error, horizon=horizon, dwell_mode=dwell_mode, seed=seed,
        sensor_ids=tuple(active_ids))


def _index_list(rd: _Reader, value: Any, where: str, n: int) -> tuple[int, ...] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not value:
        raise rd.fail(where, 'must be a non-empty list of state indices')
    out = tuple(rd.integer(v, f'{where}[{k}]', minimum=0) for k, v in enumerate(value))
    for k, v in enumerate(out):
        if v >= n:
            raise rd.fail(f'{where}[{k}]', f'index {v} out of range for n = {n}')
    return out


def _network(rd: _Reader, value: Any, where: str, A: Array,
             sensors: Mapping[int, Sensor]) -> Network:
    m = rd.mapping(value, where, required=('name', 'members', 'edges', 'reporting', 'L'),
                   optional=('alpha', 'observer_poles', 'observer_gains'))
    name = rd.string(m['name'], f'{where}.name')
    if not isinstance(m['members'], list) or len(m['members']) < 1:
        raise rd.fail(f'{where}.members', 'must be a non-empty list of sensor ids')
    members_list = [rd.integer(v, f'{where}.members[{k}]') for k, v in enumerate(m['members'])]
    for k, sid in enumerate(members_list):
        if sid not in sensors:
            raise rd.fail(f'{where}.members[{k}]', f'unknown sensor id {sid}')
    if len(set(members_list)) != len(members_list):
        raise rd.fail(f'{where}.members', 'duplicate sensor ids')
    members = tuple(sorted(members_list))
    if not isinstance(m['edges'], list):
        raise rd.fail(f'{where}.edges', 'must be a list of [a, b] pairs')
    edges: list[tuple[int, int]] = []
    for k, e in enumerate(m['edges']):
        ew = f'{where}.edges[{k}]'
        if not isinstance(e, list) or len(e) != 2:
            raise rd.fail(ew, f'must be a pair [a, b], got {e!r}')
        a, b = (rd.integer(e[0], ew), rd.integer(e[1], ew))
        if a not in members or b not in members:
            raise rd.fail(ew, f'edge {[a, b]} names a sensor outside the network {list(members)}')
        if a == b:
            raise rd.fail(ew, f'self-loop {[a, b]}')
        pair = (min(a, b), max(a, b))
        if pair in edges:
            raise rd.fail(ew, f'duplicate edge {[a, b]}')
        edges.append(pair)
    reporting = rd.integer(m['reporting'], f'{where}.reporting')
    if reporting not in members:
        raise rd.fail(f'{where}.reporting', f'reporting sensor {reporting} is not a member of '
                                            f'{list(members)}')
    L = rd.integer(m['L'], f'{where}.L', minimum=1 if len(members) > 1 else 0)
    alpha: float | None = None
    if 'alpha' in m and m['alpha'] != 'auto':
        alpha = rd.number(m['alpha'], f'{where}.alpha')
    n = A.shape[0]
    if ('observer_poles' in m) == ('observer_gains' in m):
        raise rd.fail(where, 'give exactly one of "observer_poles" or "observer_gains"')
    obs_poles: tuple[float, ...] | None = None
    gains: dict[int, Array] | None = None
    if 'observer_poles' in m:
        obs_poles = rd.poles(m['observer_poles'], f'{where}.observer_poles', n)
    else:
        og = m['observer_gains']
        if not isinstance(og, Mapping):
            raise rd.fail(f'{where}.observer_gains', 'must map each member id to its gain')
        by_id = {str(k): v for k, v in og.items()}
        extra = sorted(set(by_id) - {str(i) for i in members})
        if extra:
            raise rd.fail(f'{where}.observer_gains', f'gains for non-members {extra}')
        gains = {}
        for i in members:
            if str(i) not in by_id:
                raise rd.fail(f'{where}.observer_gains', f'missing the gain of sensor {i}')
            gains[i] = rd.array(by_id[str(i)], f'{where}.observer_gains.{i}', ndim=2,
                                shape=(n, sensors[i].C.shape[0]))
    return build_network(name=name, members=members, edges=edges, reporting=reporting, L=L,
                         alpha=alpha, A=A, sensors=sensors, poles=obs_poles, gains=gains,
                         where=where, source=rd.source)


def build_network(*, name: str, members: Sequence[int], edges: Sequence[tuple[int, int]],
                  reporting: int, L: int, alpha: float | None, A: Array,
                  sensors: Mapping[int, Sensor], poles: Sequence[float] | None = None,
                  gains: Mapping[int, Array] | None = None, where: str = 'network',
                  source: str | None = None) -> Network:
    """Design and validate a network: Laplacian, connectivity, ``alpha`` (``None`` = the default
    ``2 / (lambda_2 + lambda_max)``), observer gains placed on ``poles`` (or the given
    ``gains``), collective detectability and ``A - G C`` Schur.

    Used by the loader and to re-design a network for the survivors of a crash
    (:func:`dsn_core.faults.survivor_network`). ``members`` must be ascending, ``edges`` pairs
    ``(a, b)`` with ``a < b`` among them. Raises :class:`ScenarioError` naming ``where``.
    """
    def fail(field: str, problem: str) -> ScenarioError:
        return ScenarioError(field, problem, source=source)

    members = tuple(members)
    Lap = design.laplacian(members, edges)
    spec = design.graph_spectrum(Lap)
    if len(members) > 1 and spec.lambda_2 <= 1e-9:
        raise fail(f'{where}.edges', f'graph over {list(members)} is not connected')
    if alpha is None:
        alpha = spec.default_alpha if len(members) > 1 else 0.0
    if len(members) > 1 and not 0.0 < alpha < 2.0 / spec.lambda_max:
        raise fail(f'{where}.alpha', f'must lie in (0, 2/lambda_max) = (0, '
                                     f'{2.0 / spec.lambda_max:.6g}), got {alpha:.6g}')
    C_stack = np.vstack([sensors[i].C for i in members])
    obs_poles = tuple(poles) if poles is not None else None
    if obs_poles is not None:
        G = design.place_observer(A, C_stack, obs_poles, field=f'{where}.observer_poles')
        per = design.split_observer_gain(G, [sensors[i].C.shape[0] for i in members])
        gains = dict(zip(members, per, strict=True))
    else:
        assert gains is not None
        if not design.is_detectable(A, C_stack):
            raise DesignError(f'{where}.observer_gains', '(A, C) is not collectively '
                              'detectable over the network', source=source)
    G = design.stack_observer_gain([gains[i] for i in members])
    F = A - G @ C_stack
    if not design.is_schur(F):
        raise fail(where, f'A - G C is not Schur stable (spectral radius '
                          f'{design.spectral_radius(F):.6g})')
    return Network(name=name, members=members, edges=tuple(edges), reporting=reporting, L=L,
                   alpha=float(alpha), laplacian=Lap, spectrum=spec,
                   lambda_c=spec.contraction(alpha) if len(members) > 1 else 0.0,
                   gains=dict(gains), observer_poles_requested=obs_poles,
                   observer_poles_achieved=np.asarray(np.linalg.eigvals(F), dtype=complex))


TASK_KEYS = ('network', 'D', 'center', 'radius', 'dwell', 'reference')


def _task_D(rd: _Reader, value: Any, where: str, n: int) -> Array:
    m = rd.mapping(value, where, required=TASK_KEYS)
    return rd.array(m['D'], f'{where}.D', ndim=2, shape=(None, n))


def _task(rd: _Reader, value: Any, where: str, index: int, A: Array, B: Array,
          networks: Mapping[str, Network], prev_center: Array,
          pos_index: tuple[int, ...] | None, vel_index: tuple[int, ...] | None) -> Task:
    n = A.shape[0]
    m = rd.mapping(value, where, required=TASK_KEYS)
    net_name = rd.string(m['network'], f'{where}.network')
    if net_name not in networks:
        raise rd.fail(f'{where}.network', f'unknown network {net_name!r} (known: '
                                          f'{sorted(networks)})')
    D = rd.array(m['D'], f'{where}.D', ndim=2, shape=(None, n))
    center = rd.array(m['center'], f'{where}.center', ndim=1, shape=(D.shape[0],))
    if prev_center.shape != center.shape:
        raise rd.fail(f'{where}.center', f'has {center.size} entries but the previous task '
                                         f'centre has {prev_center.size}')
    radius = rd.number(m['radius'], f'{where}.radius', positive=True)
    dwell = rd.integer(m['dwell'], f'{where}.dwell', minimum=1)
    ref = _reference(rd, m['reference'], f'{where}.reference', A, B, prev_center, center,
                     pos_index, vel_index)
    scale = max(1.0, float(np.max(np.abs(center))))
    if np.max(np.abs(D @ ref.r[0] - prev_center)) > REFERENCE_TOL * scale * 1e3:
        raise rd.fail(f'{where}.reference', f'D r(1) = {(D @ ref.r[0]).tolist()} does not '
                                            f'start at the previous centre '
                                            f'{prev_center.tolist()}')
    if np.max(np.abs(D @ ref.r[-1] - center)) > REFERENCE_TOL * scale * 1e3:
        raise rd.fail(f'{where}.reference', f'D r(T) = {(D @ ref.r[-1]).tolist()} does not '
                                            f'end at the centre {center.tolist()}')
    return Task(index=index, network=networks[net_name], D=D, center=center, radius=radius,
                dwell=dwell, reference=ref)


def _reference(rd: _Reader, value: Any, where: str, A: Array, B: Array, start: Array,
               end: Array, pos_index: tuple[int, ...] | None,
               vel_index: tuple[int, ...] | None) -> Reference:
    if not isinstance(value, Mapping) or 'type' not in value:
        raise rd.fail(where, 'must be a mapping with a "type" (spline or samples)')
    kind = rd.string(value['type'], f'{where}.type', choices=('spline', 'samples'))
    if kind == 'spline':
        m = rd.mapping(value, where, required=('type', 'samples'),
                       optional=('via', 'boundary'))
        if pos_index is None or vel_index is None:
            raise rd.fail(where, 'spline references need plant.position_index and '
                                 'plant.velocity_index')
        if len(pos_index) != start.size or len(vel_index) != start.size:
            raise rd.fail(where, 'plant.position_index / velocity_index must have one entry '
                                 'per centre coordinate')
        samples = rd.integer(m['samples'], f'{where}.samples', minimum=4)
        via_raw = m.get('via', [])
        via = [] if not via_raw else list(rd.array(via_raw, f'{where}.via', ndim=2,
                                                   shape=(None, start.size)))
        boundary = rd.string(m.get('boundary', 'clamped'), f'{where}.boundary',
                             choices=('clamped', 'natural'))
        ref = spline_reference(A, B, position_index=pos_index, velocity_index=vel_index,
                               start=start, end=end, via=via, samples=samples,
                               boundary=boundary)
    else:
        m = rd.mapping(value, where, required=('type', 'r', 'u'))
        r = rd.array(m['r'], f'{where}.r', ndim=2, shape=(None, A.shape[0]))
        u = rd.array(m['u'], f'{where}.u', ndim=2, shape=(r.shape[0], B.shape[1]))
        ref = Reference(r=r, u=u)
    res = dynamics_residual(A, B, ref)
    if res > REFERENCE_TOL:
        raise rd.fail(where, f'violates r(l+1) = A r(l) + B u(l) (relative residual '
                             f'{res:.3g} > {REFERENCE_TOL:g})')
    eq = equilibrium_residual(A, B, ref)
    if eq > REFERENCE_TOL:
        raise rd.fail(where, f'final state is not an equilibrium held with u = 0 (relative '
                             f'residual of A r(T) - r(T), B u(T): {eq:.3g})')
    return ref
