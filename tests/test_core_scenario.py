"""Scenario validation: every listed violation is refused with the field named."""

from __future__ import annotations

from pathlib import Path

import pytest

from dsn_core.errors import ScenarioError
from dsn_core.scenario import load_scenario, scenario_from_dict

from helpers import MIXED, PAPER, raw


def _set(d, path, value):
    keys = path.split('.')
    for k in keys[:-1]:
        d = d[int(k)] if isinstance(d, list) else d[k]
    last = keys[-1]
    if isinstance(d, list):
        d[int(last)] = value
    elif value is _DELETE:
        del d[last]
    else:
        d[last] = value


_DELETE = object()

# (mutation path, new value, expected field in the message, expected words)
MUTATIONS = [
    ('plant.A', [[1, 0], [0, 1]], 'plant.B', 'shape'),
    ('plant.A', [[1, 0.01, 0], [0, 1, 0]], 'plant.A', 'square'),
    ('plant.x1', [1, 2, 3], 'plant.x1', 'shape'),
    ('plant.x1', [100, float('nan'), 20, 0], 'plant.x1', 'finite'),
    ('plant.B', [[0, 0], [float('inf'), 0], [0, 0], [0, 0.01]], 'plant.B', 'finite'),
    ('controller.poles', [1.2, 0.1, 0.1, 0.1], 'controller.poles', 'unit circle'),
    ('controller', {'K': [[0, 0, 0, 0], [0, 0, 0, 0]]}, 'controller', 'Schur'),
    ('controller.poles', [0.1, 0.1, 0.1, 0.1], 'controller.poles', 'cannot be placed'),
    ('networks.0.edges', [[1, 2], [3, 4]], 'networks[0].edges', 'not connected'),
    ('networks.0.alpha', 0.9, 'networks[0].alpha', '(0, 2/lambda_max)'),
    ('networks.0.alpha', -0.1, 'networks[0].alpha', '(0, 2/lambda_max)'),
    ('networks.0.reporting', 7, 'networks[0].reporting', 'not a member'),
    ('networks.0.members', [1, 3], 'networks[0].edges', 'outside the network'),
    ('networks.0.members', [1, 99], 'networks[0].members[1]', 'unknown sensor'),
    ('networks.0.L', 0, 'networks[0].L', '>= 1'),
    ('tasks.0.radius', 0, 'tasks[0].radius', '> 0'),
    ('tasks.0.radius', -3, 'tasks[0].radius', '> 0'),
    ('tasks.1.dwell', 0, 'tasks[1].dwell', '>= 1'),
    ('tasks.1.network', 'dsn9', 'tasks[1].network', 'unknown network'),
    ('tasks.0.center', [50, 5, 1], 'tasks[0].center', 'shape'),
    ('tasks.0.reference', {'type': 'spline', 'samples': 2}, 'tasks[0].reference.samples',
     '>= 4'),
    ('tasks.0.reference', {'type': 'bezier'}, 'tasks[0].reference.type', 'one of'),
    ('noise.process.distribution', 'gaussian', 'noise.process.distribution', 'one of'),
    ('bounds.q_w', -1, 'bounds.q_w', '>= 0'),
    ('bounds.q_w', 'big', 'bounds.q_w', 'number'),
    ('trigger.dwell_mode', 'sometimes', 'trigger.dwell_mode', 'one of'),
    ('plant.colour', 'red', 'plant', 'unknown key'),
    ('horizon', 0, 'horizon', '>= 1'),
    ('tasks', [], 'tasks', 'non-empty'),
]


@pytest.mark.parametrize('path,value,field,words', MUTATIONS,
                         ids=[f'{m[0]}={m[1]!r}'[:60] for m in MUTATIONS])
def test_each_violation_names_its_field(path, value, field, words):
    d = raw(PAPER)
    _set(d, path, value)
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(d, source='mut.yaml')
    msg = str(exc.value)
    assert msg.startswith('mut.yaml: '), msg
    assert field in msg, msg
    assert words in msg, msg
    assert '\n' not in msg


def test_missing_key_is_named():
    d = raw(PAPER)
    del d['tasks'][0]['dwell']
    with pytest.raises(ScenarioError, match=r"tasks\[0\]: missing key\(s\) \['dwell'\]"):
        scenario_from_dict(d)


def test_unknown_top_level_key():
    d = raw(PAPER)
    d['colour'] = 1
    with pytest.raises(ScenarioError, match='unknown key'):
        scenario_from_dict(d)


def test_undetectable_network():
    d = raw(PAPER)
    for s in d['sensors'][:4]:
        s['C'] = [[1, 0, 0, 0]]                  # nobody in DSN 1 measures p_y
    with pytest.raises(ScenarioError, match=r'networks\[0\].*not collectively detectable'):
        scenario_from_dict(d)


def test_reference_violating_the_dynamics():
    sc = load_scenario(PAPER)
    ref = sc.task(1).reference
    r = ref.r.tolist()
    u = ref.u.tolist()
    u[10][0] += 1.0
    d = raw(PAPER)
    d['tasks'][0]['reference'] = {'type': 'samples', 'r': r, 'u': u}
    with pytest.raises(ScenarioError, match=r'tasks\[0\].reference: violates r\(l\+1\)'):
        scenario_from_dict(d)


def test_reference_ending_off_equilibrium():
    sc = load_scenario(PAPER)
    ref = sc.task(1).reference
    r = ref.r[:-5].tolist()          # drop the final samples: ends moving
    u = ref.u[:-5].tolist()
    d = raw(PAPER)
    d['tasks'][0]['reference'] = {'type': 'samples', 'r': r, 'u': u}
    with pytest.raises(ScenarioError, match='not an equilibrium'):
        scenario_from_dict(d)


def test_explicit_samples_equal_to_the_spline_load():
    sc = load_scenario(PAPER)
    ref = sc.task(1).reference
    d = raw(PAPER)
    d['tasks'][0]['reference'] = {'type': 'samples', 'r': ref.r.tolist(), 'u': ref.u.tolist()}
    sc2 = scenario_from_dict(d)
    assert (sc2.task(1).reference.r == ref.r).all()


def test_malformed_yaml_and_missing_file(tmp_path: Path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: [unclosed\n')
    with pytest.raises(ScenarioError, match='bad.yaml: line .*malformed YAML'):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(tmp_path / 'nope.yaml')
    top = tmp_path / 'list.yaml'
    top.write_text('- 1\n- 2\n')
    with pytest.raises(ScenarioError, match='must be a mapping'):
        load_scenario(top)


def test_shipped_scenarios_load():
    for p in (PAPER, MIXED):
        sc = load_scenario(p)
        assert sc.tasks and sc.networks
    mixed = load_scenario(MIXED)
    shared = set(mixed.task(1).network.members) & set(mixed.task(2).network.members)
    assert shared == {3}
    assert {n.L for n in mixed.networks.values()} == {3, 7}
