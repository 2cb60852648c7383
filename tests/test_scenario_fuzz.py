"""Property test: a randomly mutated scenario either loads (and certifies) or is refused with
the project's validation error, never anything else (issue 5)."""

from __future__ import annotations

import copy
import math
from typing import Any
import warnings

from hypothesis import event, given, HealthCheck, settings
from hypothesis import strategies as st
import pytest

from dsn_core.certify import certify
from dsn_core.errors import ScenarioError, UnstableErrorSystemWarning
from dsn_core.scenario import scenario_from_dict

from helpers import MIXED, PAPER, raw

# 2000 examples take minutes, several times longer on a loaded machine: a timeout in the middle
# is not a finding (one sent Hypothesis shrinking into the unstable plant that
# test_a_nudged_unstable_plant_... now holds fixed).
pytestmark = pytest.mark.timeout(1800)

BASES = []
for path in (PAPER, MIXED):
    d = raw(path)
    d['horizon'] = 300          # keeps certify fast; the mutations may change it again
    BASES.append(d)

numbers = st.one_of(
    st.integers(min_value=-5, max_value=20),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0, 1, -1, 0.5, 1e300, -1e-300, 2 ** 63, math.nan, math.inf]))
leaves = st.one_of(numbers, st.none(), st.booleans(), st.text(max_size=6),
                   st.sampled_from(['auto', 'spline', 'samples', 'uniform', 'corner', 'dsn1',
                                    'path', 'clamped', 'consecutive']))
values = st.recursive(leaves, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=5), inner, max_size=3)),
    max_leaves=12)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            out += _paths(v, prefix + (k,))
    return out


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def _mutate(doc: dict[str, Any], data: st.DataObject) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, 3), label='mutations')):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            break
        action = data.draw(st.sampled_from(['replace', 'replace', 'delete', 'add',
                                            'nudge', 'nudge', 'nudge']), label='action')
        if action == 'nudge':                   # bias towards deep, numeric mutations
            numeric = [p for p in paths if isinstance(_get(doc, p), (int, float))
                       and not isinstance(_get(doc, p), bool)]
            paths = numeric or paths
        path = data.draw(st.sampled_from(paths), label='path')
        parent: Any = doc
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        if action == 'replace':
            parent[key] = data.draw(values, label='value')
        elif action == 'delete':
            if isinstance(parent, dict):
                del parent[key]
            else:
                parent.pop(key)
        elif action == 'add':
            target = parent[key]
            if isinstance(target, dict):
                target[data.draw(st.text(max_size=6), label='newkey')] = data.draw(values)
            elif isinstance(target, list):
                target.append(data.draw(values, label='item'))
            else:
                parent[key] = [target, target]
        else:                                   # small numeric change: keeps shapes valid
            v = parent[key]
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                factors = [-1, 0, 0.5, 0.99, 1.01, 1.5, 10, 1e-9]
                parent[key] = v * data.draw(st.sampled_from(factors))
    return doc


@pytest.mark.slow
@settings(max_examples=2000, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(base=st.sampled_from(range(len(BASES))), data=st.data())
def test_mutated_scenarios_load_or_raise_the_validation_error(base, data):
    doc = _mutate(BASES[base], data)
    with warnings.catch_warnings():
        warnings.simplefilter('error')          # a numeric warning is a failure too
        # ... but not the plain word that a mutated L or plant makes the error system unstable
        # (tests/test_stability.py tests that warning).
        warnings.simplefilter('ignore', UnstableErrorSystemWarning)
        try:
            sc = scenario_from_dict(doc, source='fuzz.yaml')
        except ScenarioError as exc:
            msg = str(exc)
            assert msg.startswith('fuzz.yaml: ') and '\n' not in msg
            event(f'refused: {exc.field.split(".")[0].split("[")[0]}')
            return
        rep = certify(sc, search_L=False)   # the search over L is test_stability.py's
    event('loaded and certified')
    assert len(rep['tasks']) == len(sc.tasks)


def test_a_nudged_unstable_plant_certifies_with_infinite_bounds_and_no_numeric_warning():
    """The case Hypothesis found (issue 13): A[1][1] of the seed x10. The tight coefficients
    stop once ||Psi^m|| passes 1e100 and are +inf from there (no certificate, never NaN), and
    the paper mode's Lyapunov equation, ill-conditioned for the direct solve, is summed as a
    series instead of warning. Loading says, once per network, that its error system is
    unstable; nothing else warns."""
    from dsn_core.bounds import tight_coefficients
    doc = copy.deepcopy(BASES[0])
    doc['plant']['A'][1][1] *= 10
    doc['horizon'] = 1500  # ||Psi^m|| ~ 1.65^m passes 1e100 near m = 460
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        warnings.simplefilter('always', UnstableErrorSystemWarning)
        with pytest.warns(UnstableErrorSystemWarning) as unstable:
            sc = scenario_from_dict(doc, source='fuzz.yaml')
        assert sorted(w.message.network for w in unstable) == sorted(sc.networks)
        rep = certify(sc, search_L=False)   # the search over L is test_stability.py's
        tc = tight_coefficients(sc, 1)
        far = tc.bounds(10 ** 12, 0.0, 0.0)
    assert len(rep['tasks']) == len(sc.tasks)
    assert not tc.converged and tc.spectral_radius > 1
    assert math.isinf(far.h_e) and math.isinf(far.hbar_c) and math.isinf(far.h_c)
    early = tc.bounds(1, 1.0, 1.0)
    assert math.isfinite(early.h_e)  # the first steps are still bounded
