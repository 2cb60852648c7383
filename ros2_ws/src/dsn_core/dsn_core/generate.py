"""Generated scenarios at scale (issue 13): ``K`` networks of ``N`` sensors each, one task each.

Everything but the networks, the rounds per step and the task list is the seed scenario's
(SPEC 6): plant, noise, bounds, controller poles, observer poles, ``D``, dwell, clamped spline
references and the start position. Sensor ids are ``1..K N``; network ``k`` (``k = 1..K``)
holds ids ``(k-1) N + 1 .. k N``; odd ids measure ``p_x`` and even ids ``p_y`` as in the seed,
so every network of ``N >= 2`` consecutive ids sees both positions (collectively detectable).
Its reporting sensor is its lowest id. Task ``k`` uses network ``k``; its target cycles
through the seed's three targets (centre, radius, reference samples), so consecutive targets
always differ and the first task is the seed's task 1.

Graphs over a network's members ``m_0 < ... < m_{N-1}``:

``ring``
    ``m_0 - m_1 - ... - m_{N-1} - m_0`` (for ``N = 2`` the single edge).
``grid``
    ``c = ceil(sqrt(N))`` columns and ``ceil(N / c)`` rows filled row by row (the last row may
    be short); edges to the right and downward neighbours. Connected by construction.
``random-geometric``
    ``N`` points uniform on the unit square from ``np.random.default_rng([seed, k])``; an edge
    where two points are closer than the radius, starting at ``sqrt(2 ln N / N)`` (about
    twice the connectivity threshold) and raised by 10 % over the same points until the graph
    is connected (it is once the radius exceeds ``sqrt(2)``).

Rounds per step ``L``: unless given, each network gets the smallest ``L`` in ``1..L_max`` at
which its task's error system is stable and its certified trigger can fire
(:func:`dsn_core.stability.search_L`); none raises :class:`~dsn_core.errors.GenerateError`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
import textwrap
from typing import Any
import warnings

import numpy as np
import yaml

from dsn_core import stability
from dsn_core.errors import GenerateError, UnstableErrorSystemWarning
from dsn_core.scenario import Scenario, scenario_from_dict, scenario_from_yaml

GRAPHS = ('ring', 'grid', 'random-geometric')
#: Growth of the random-geometric radius per retry.
RADIUS_GROWTH = 1.1

# The seed scenario (SPEC 6; scenarios/paper.yaml), copied so that the core needs no file.
_DT = 0.01
_PLANT: dict[str, Any] = {
    'dt': _DT,
    'A': [[1, _DT, 0, 0], [0, 1, 0, 0], [0, 0, 1, _DT], [0, 0, 0, 1]],
    'B': [[0, 0], [_DT, 0], [0, 0], [0, _DT]],
    'x1': [100, -0.1, 20, -0.06],
    'position_index': [0, 2],
    'velocity_index': [1, 3],
}
_C_PX = [[1, 0, 0, 0]]
_C_PY = [[0, 0, 1, 0]]
_CONTROLLER_POLES = [-0.1, -0.1, 0.1, 0.1]
_OBSERVER_POLES = [-0.2, -0.1, 0.1, 0.2]
_START = [100, 20]
_D = [[1, 0, 0, 0], [0, 0, 1, 0]]
_DWELL = 2
#: The seed's targets: (centre, radius, reference samples), cycled over the tasks.
_TARGETS: tuple[tuple[list[int], int, int], ...] = (
    ([50, 5], 5, 501), ([20, 50], 10, 301), ([80, 60], 15, 601))
_NOISE = {'process': {'distribution': 'uniform', 'half_width': 0.005},
          'measurement': {'distribution': 'uniform', 'half_width': 0.01},
          'initial_error': {'distribution': 'uniform', 'half_width': 5.0}}
_BOUNDS: dict[str, Any] = {'q_w': 0.01, 'q_v': 0.01, 'q_x': 10.0, 'q_r': 'auto'}
#: Steps of horizon per reference sample (the seed: 3000 for 1403 samples), plus a margin.
_HORIZON_PER_SAMPLE = 2
_HORIZON_MARGIN = 200


@dataclass(frozen=True)
class GenerateOptions:
    """What to generate.

    Attributes
    ----------
    sensors
        ``N``, sensors per network (``>= 2``).
    networks
        ``K``, networks and tasks (``>= 1``).
    graph
        One of :data:`GRAPHS`.
    seed
        Seed of the random-geometric points and the scenario's ``seed`` (noise).
    L
        Rounds per step of every network (``None``: the smallest at which each network's error
        system is stable and its trigger can fire).
    L_max
        End of the search over ``L``.
    """

    sensors: int
    networks: int = 1
    graph: str = 'ring'
    seed: int = 1
    L: int | None = None
    L_max: int = stability.DEFAULT_L_MAX

    def check(self) -> None:
        """Raise :class:`GenerateError` naming the first bad option."""
        if self.sensors < 2:
            raise GenerateError('sensors', f'need at least 2 sensors per network, got '
                                           f'{self.sensors}')
        if self.networks < 1:
            raise GenerateError('networks', f'need at least 1 network, got {self.networks}')
        if self.graph not in GRAPHS:
            raise GenerateError('graph', f'unknown graph {self.graph!r} (known: '
                                         f'{", ".join(GRAPHS)})')
        if self.L is not None and self.L < 1:
            raise GenerateError('L', f'need at least 1 round per step, got {self.L}')
        if self.L_max < 1:
            raise GenerateError('L_max', f'must be >= 1, got {self.L_max}')
        if self.seed < 0:
            raise GenerateError('seed', f'must be >= 0, got {self.seed}')


# --------------------------------------------------------------------------------------
# Graphs: edges (a, b), a < b, over positions 0..N-1, in ascending order.


def ring_edges(N: int) -> list[tuple[int, int]]:
    """The ring ``0 - 1 - ... - N-1 - 0`` (``N = 2``: one edge)."""
    pairs = {(min(i, (i + 1) % N), max(i, (i + 1) % N)) for i in range(N)}
    return sorted(pairs)


def grid_shape(N: int) -> tuple[int, int]:
    """``(rows, columns)`` of the most nearly square grid holding ``N`` cells row by row."""
    cols = math.isqrt(N - 1) + 1 if N > 1 else 1
    return -(-N // cols), cols


def grid_edges(N: int) -> list[tuple[int, int]]:
    """Right and downward neighbours of the grid of :func:`grid_shape`, filled row by row."""
    _, cols = grid_shape(N)
    out = []
    for i in range(N):
        if (i + 1) % cols and i + 1 < N:
            out.append((i, i + 1))
        if i + cols < N:
            out.append((i, i + cols))
    return sorted(out)


def is_connected(N: int, edges: Sequence[tuple[int, int]]) -> bool:
    """Whether the graph over ``0..N-1`` is connected (breadth-first search)."""
    adj: list[list[int]] = [[] for _ in range(N)]
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    seen = {0}
    todo = [0]
    while todo:
        for j in adj[todo.pop()]:
            if j not in seen:
                seen.add(j)
                todo.append(j)
    return len(seen) == N


def random_geometric_edges(N: int, rng: np.random.Generator) -> tuple[list[tuple[int, int]],
                                                                       float]:
    """A connected random geometric graph over ``N`` points uniform on the unit square, and
    the radius used (see the module notes: start at ``sqrt(2 ln N / N)``, grow by 10 %)."""
    pts = rng.uniform(0.0, 1.0, size=(N, 2))
    dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    radius = math.sqrt(2.0 * math.log(N) / N) if N > 2 else 0.5
    while True:
        a, b = np.nonzero(np.triu(dist < radius, k=1))
        edges = [(int(i), int(j)) for i, j in zip(a, b, strict=True)]
        if is_connected(N, edges):
            return edges, radius
        radius *= RADIUS_GROWTH


def graph_edges(graph: str, N: int, rng: np.random.Generator) -> tuple[list[tuple[int, int]],
                                                                        str]:
    """Edges over positions ``0..N-1`` and a note saying how they were made."""
    if graph == 'ring':
        return ring_edges(N), f'ring over {N} sensors in id order'
    if graph == 'grid':
        rows, cols = grid_shape(N)
        return grid_edges(N), f'{rows} x {cols} grid filled row by row in id order'
    edges, radius = random_geometric_edges(N, rng)
    return edges, (f'random geometric graph, {N} points uniform on the unit square, '
                   f'radius {radius:.4g} (the first connected one)')


# --------------------------------------------------------------------------------------
# The scenario dictionary.


@dataclass(frozen=True)
class Generated:
    """A generated scenario: the YAML text (commented), its dictionary, the graph notes and
    the verification line (``None``: not simulated)."""

    text: str
    data: dict[str, Any]
    scenario: Scenario
    notes: tuple[str, ...]
    verified: str | None


def scenario_dict(opts: GenerateOptions, L: Sequence[int]) -> tuple[dict[str, Any], list[str]]:
    """The scenario dictionary of ``opts`` with ``L[k]`` rounds in network ``k + 1``, and a
    note per network on its graph."""
    N, K = opts.sensors, opts.networks
    ids = list(range(1, N * K + 1))
    sensors = [{'id': i, 'C': _C_PX if i % 2 else _C_PY} for i in ids]
    networks: list[dict[str, Any]] = []
    tasks: list[dict[str, Any]] = []
    notes: list[str] = []
    for k in range(K):
        members = ids[k * N:(k + 1) * N]
        edges, note = graph_edges(opts.graph, N, np.random.default_rng([opts.seed, k]))
        name = f'dsn{k + 1}'
        notes.append(f'{name}: sensors {members[0]}-{members[-1]}, {note}, '
                     f'{len(edges)} edges')
        networks.append({'name': name, 'members': members,
                         'edges': [[members[a], members[b]] for a, b in edges],
                         'reporting': members[0], 'L': int(L[k]), 'alpha': 'auto',
                         'observer_poles': list(_OBSERVER_POLES)})
        centre, radius, samples = _TARGETS[k % len(_TARGETS)]
        tasks.append({'network': name, 'D': [list(r) for r in _D], 'center': list(centre),
                      'radius': radius, 'dwell': _DWELL,
                      'reference': {'type': 'spline', 'samples': samples,
                                    'boundary': 'clamped'}})
    samples_total = sum(int(t['reference']['samples']) for t in tasks)
    horizon = _HORIZON_PER_SAMPLE * samples_total + _HORIZON_MARGIN
    graph = opts.graph
    data: dict[str, Any] = {
        'name': f'{graph}-n{N}-k{K}',
        'description': (f'Generated: {K} network(s) of {N} sensors ({graph}), one task per '
                        f'network, in the style of the seed scenario (SPEC 6).'),
        'seed': opts.seed,
        'horizon': horizon,
        'plant': {key: (list(v) if isinstance(v, list) else v) for key, v in _PLANT.items()},
        'sensors': sensors,
        'controller': {'poles': list(_CONTROLLER_POLES)},
        'networks': networks,
        'start': {'position': list(_START)},
        'tasks': tasks,
        'noise': {key: dict(v) for key, v in _NOISE.items()},
        'bounds': dict(_BOUNDS),
        'trigger': {'dwell_mode': 'consecutive'},
    }
    return data, notes


def _quiet_load(data: dict[str, Any], source: str) -> Scenario:
    """Load ``data`` without the unstable-``L`` warning (the search below is the answer)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UnstableErrorSystemWarning)
        return scenario_from_dict(data, source=source)


def search_rounds(opts: GenerateOptions) -> list[int]:
    """Per network, the smallest ``L`` in ``1..L_max`` at which its task's error system is
    stable and its trigger can fire (:func:`dsn_core.stability.search_L`).

    The networks of a ring or grid are the same graph over shifted ids, with the same
    measurement pattern when ``N`` is even, and the steady bound that decides firing depends
    on the task only through its radius: such tasks are searched once per radius.
    Random-geometric networks differ and are each searched.
    """
    data, _ = scenario_dict(opts, [1] * opts.networks)
    sc = _quiet_load(data, '<generate>')
    same = opts.graph != 'random-geometric' and opts.sensors % 2 == 0
    found: dict[object, int] = {}
    out: list[int] = []
    for task in sc.tasks:
        key = task.radius if same else task.index
        if key not in found:
            found[key] = _firing_L(sc, task.index, opts.L_max)
        out.append(found[key])
    return out


def _firing_L(sc: Scenario, eta: int, L_max: int) -> int:
    """The smallest firing ``L`` of task ``eta`` or one :class:`GenerateError` saying why."""
    res = stability.search_L(sc, eta, L_max=L_max)
    if res.smallest_firing_L is not None:
        return res.smallest_firing_L
    why = ('its error system is unstable for every L' if res.smallest_stable_L is None
           else f'its error system is stable from L = {res.smallest_stable_L} but the steady '
                'tight bound stays above the radius')
    raise GenerateError('L', f'network {sc.task(eta).network.name}: no L in 1..{L_max} lets '
                             f'its trigger fire ({why}); raise --L-max or use fewer sensors')


def _comment_block(lines: Sequence[str]) -> str:
    """``lines`` as ``#`` comments wrapped at 99 columns; the command line is never wrapped
    (it must stay copyable as it was given)."""
    out = []
    for ln in lines:
        parts = [ln] if ln.startswith('Command: ') else textwrap.wrap(
            ln, 97, break_on_hyphens=False)
        out += [f'# {part}\n' for part in parts] or ['#\n']
    return ''.join(out)


class _Block(dict):  # type: ignore[type-arg]
    """A mapping always written in block style (the top-level sections)."""


def _scalar(v: Any) -> bool:
    return isinstance(v, (int, float, str, bool)) or v is None


def _flat(v: Any) -> bool:
    """A scalar, a list of scalars or a list of lists of scalars (a matrix, an edge list)."""
    return _scalar(v) or (isinstance(v, list) and all(
        _scalar(e) or (isinstance(e, list) and all(_scalar(f) for f in e)) for e in v))


class _Dumper(yaml.SafeDumper):
    """Flow style for matrices, id lists and small flat mappings (a sensor, a reference), as in
    the seed file; block style otherwise; no aliases (the same list twice is written twice)."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    return dumper.represent_sequence('tag:yaml.org,2002:seq', data, flow_style=_flat(data))


def _represent_dict(dumper: yaml.SafeDumper, data: dict[str, Any]) -> yaml.Node:
    flow = len(data) <= 3 and all(_flat(v) for v in data.values())
    return dumper.represent_mapping('tag:yaml.org,2002:map', data.items(), flow_style=flow)


def _represent_block(dumper: yaml.SafeDumper, data: _Block) -> yaml.Node:
    return dumper.represent_mapping('tag:yaml.org,2002:map', data.items(), flow_style=False)


_Dumper.add_representer(list, _represent_list)
_Dumper.add_representer(dict, _represent_dict)
_Dumper.add_representer(_Block, _represent_block)


_SECTION_NOTES = {
    'plant': 'x(t+1) = A x(t) + B u(t) + w(t), state (p_x, v_x, p_y, v_y): the seed plant',
    'sensors': 'y_i(t) = C_i x(t) + v_i(t); odd ids measure p_x, even ids p_y (as the seed)',
    'controller': 'eig(A + B K), by pole placement (the seed poles)',
    'networks': ('L consensus rounds per step; alpha auto = 2 / (lambda_2 + lambda_max); '
                 'observer_poles = eig(A - G C) of the stacked network (the seed poles); '
                 'reporting = the only sensor that sends estimates to the robot'),
    'start': 'c_0; task 1 starts here at rest (the seed start)',
    'tasks': ("||D x - center|| <= radius held for `dwell` steps; task k uses network k; the "
              "seed's targets in turn, clamped splines from the previous centre"),
    'noise': 'element-wise uniform on [-half_width, half_width] (the seed noise)',
    'bounds': 'the norm bounds the certified trigger assumes (the seed bounds)',
    'trigger': 'consecutive dwell (what the task definition requires)',
}


def to_yaml(data: dict[str, Any], header: Sequence[str]) -> str:
    """``data`` as YAML with ``header`` as a comment block and a comment per section."""
    parts = [_comment_block(header)]
    for key, value in data.items():
        note = _SECTION_NOTES.get(key)
        if note:
            parts.append('\n' + _comment_block([note]))
        top = _Block({key: _Block(value) if isinstance(value, dict) else value})
        parts.append(yaml.dump(top, Dumper=_Dumper, sort_keys=False, width=99))
    return ''.join(parts)


def generate(opts: GenerateOptions, *, command: str | None = None,
             verify: bool = True) -> Generated:
    """Generate, validate and comment the scenario of ``opts``.

    ``command`` (the exact command line) goes into the header. The text is reloaded with
    :func:`dsn_core.scenario.scenario_from_yaml`, exactly as a file would be. With ``verify``
    the mission is simulated once (:func:`dsn_core.simulate.simulate`, the scenario seed, tight
    bounds, lossless) and must complete within the horizon, or :class:`GenerateError`; the
    header says so. The result is deterministic in ``opts`` (and ``command``).
    """
    opts.check()
    L = [opts.L] * opts.networks if opts.L is not None else search_rounds(opts)
    data, notes = scenario_dict(opts, L)
    how = ('as given (--L)' if opts.L is not None else
           f'the smallest in 1..{opts.L_max} at which the error system is stable and the '
           'trigger can fire (dsn_core.stability.search_L)')
    header = [
        f"Generated by dsn-nav generate (dsn_core.generate): {data['name']}",
        *([f'Command: {command}'] if command else []),
        f'{opts.networks} network(s) of {opts.sensors} sensors, graph {opts.graph}, seed '
        f'{opts.seed}; one task per network.',
        *notes,
        f"L per network: {', '.join(str(v) for v in L)}, {how}.",
        'Plant, noise, bounds, controller and observer poles, D, dwell and the spline '
        "references are the seed scenario's (SPEC 6; scenarios/paper.yaml).",
        'Every key is validated by dsn_core.scenario.load_scenario.',
    ]
    source = f"<generated {data['name']}>"
    sc = scenario_from_yaml(to_yaml(data, header), source=source)
    verified = verify_mission(sc) if verify else None
    if verified is not None:
        header.append(verified)
    text = to_yaml(data, header)
    return Generated(text=text, data=data, scenario=scenario_from_yaml(text, source=source),
                     notes=tuple(notes), verified=verified)


def verify_mission(sc: Scenario) -> str:
    """Simulate ``sc`` once (its seed, tight bounds) and return a line saying that the mission
    completed, or raise :class:`GenerateError`."""
    from dsn_core.simulate import simulate  # the simulator is needed only here
    s = simulate(sc, sc.seed).summary()
    if not s['mission_complete']:
        raise GenerateError('tasks', f"the generated mission does not complete in simulate "
                                     f"(seed {sc.seed}, tight bounds): {s['steps']} steps, "
                                     f"switches at {s['switch_times']}"
                                     + (f", {s['stop_reason']}" if s.get('stop_reason') else ''))
    return (f"Verified: dsn-nav simulate (seed {sc.seed}, tight bounds) completes the mission "
            f"in {s['steps']} of {sc.horizon} steps, switches at {s['switch_times']}, "
            f"bound violations {s['bound_violations']}.")


def degree(scenario: Scenario, name: str) -> float:
    """Mean degree ``2 |E| / N`` of network ``name`` of ``scenario``."""
    net = scenario.networks[name]
    return 2.0 * len(net.edges) / net.size
