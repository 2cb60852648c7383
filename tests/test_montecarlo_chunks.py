"""A Monte Carlo experiment in chunks of runs: the same numbers, bit for bit, as in one batch."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from dsn_core import montecarlo
from dsn_core.bounds import tight_coefficients
from dsn_core.cli import main
from dsn_core.errors import DsnCoreError
from dsn_core.loss import LossModel
from dsn_core.montecarlo import (
    default_chunk,
    error_over_bound,
    MonteCarloResult,
    run_montecarlo,
    run_montecarlo_chunked,
)
from dsn_core.scenario import with_noise

from helpers import PAPER

PER_STEP = ('est_error', 'track_error', 'f', 'h_e', 'h_c', 'hbar_e', 'hbar_c', 'eta', 'x', 'u')
RUNS = 7
H = 700              # task 1 done at ~407, task 2 at ~626: two switches, runs end at H


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


@pytest.fixture(scope='module')
def whole(paper) -> MonteCarloResult:
    return run_montecarlo(paper, RUNS, seed=5, horizon=H, record_xhat=True)


@pytest.mark.parametrize('start,size', [(0, 1), (1, 3), (4, 3), (6, 1), (2, 5)])
def test_a_run_does_not_depend_on_the_other_runs_of_its_batch(paper, whole, start, size):
    part = run_montecarlo(paper, size, seed=5 + start, horizon=H, record_xhat=True)
    U = part.x.shape[0]
    for name in PER_STEP:
        assert _same(getattr(part, name), getattr(whole, name)[:U, start:start + size]), name
    assert _same(part.xhat, whole.xhat[:U, :, start:start + size])
    assert _same(part.switch_times, whole.switch_times[start:start + size])
    assert _same(part.steps, whole.steps[start:start + size])


@pytest.mark.parametrize('chunk', [1, 2, 3, 7, 50])      # 2 and 3 do not divide 7
def test_chunked_outputs_equal_one_batch_bit_for_bit(paper, whole, chunk, tmp_path):
    st = run_montecarlo_chunked(paper, RUNS, chunk=chunk, seed=5, horizon=H, samples=2,
                                spool=tmp_path)
    want = whole.metrics()
    got = st.metrics()
    assert list(got) == list(want)
    for name in want:
        assert _same(got[name], want[name]), name
    assert st.violations() == whole.violations()
    assert st.max_error_over_bound == {
        'estimation': error_over_bound(whole.est_error, whole.hbar_e),
        'tracking': error_over_bound(whole.track_error, whole.hbar_c)}
    assert st.max_error_over_bound_after_t1 == {
        'estimation': error_over_bound(whole.est_error[1:], whole.hbar_e[1:]),
        'tracking': error_over_bound(whole.track_error[1:], whole.hbar_c[1:])}
    assert st.max_error_over_bound['tracking'] == 1.0      # t = 1: h_c = ||x(1) - r(1)||
    assert st.max_error_over_bound_after_t1['tracking'] < 1.0
    assert st.uncertified_steps == int(np.sum(np.isinf(whole.h_c)))
    assert _same(st.switch_times, whole.switch_times)
    assert _same(st.complete, whole.complete) and _same(st.steps, whole.steps)
    assert st.seeds == whole.seeds and st.runs == RUNS
    for name in PER_STEP:                            # the sample runs, whole
        assert _same(getattr(st.sample, name), getattr(whole, name)[:, :2]), name
    assert st.sample.seeds == whole.seeds[:2]
    assert list(tmp_path.iterdir()) == []            # the spooled series are removed


def test_chunked_with_loss_keeps_trajectories_and_switches(paper):
    loss = LossModel(0.2, 9)
    whole = run_montecarlo(paper, 5, seed=9, horizon=500, loss=loss)
    st = run_montecarlo_chunked(paper, 5, chunk=2, seed=9, horizon=500, loss=loss, samples=5)
    assert _same(st.switch_times, whole.switch_times)
    for name in ('x', 'u', 'est_error', 'track_error', 'eta'):
        assert _same(getattr(st.sample, name), getattr(whole, name)), name
    # The realised-pattern bounds batch the runs of a task through BLAS products: they
    # agree to rounding, not bit for bit, across chunkings.
    for name in ('hbar_e', 'hbar_c', 'h_e', 'h_c', 'f'):
        np.testing.assert_allclose(getattr(st.sample, name), getattr(whole, name),
                                   rtol=1e-12, atol=0, err_msg=name)
    assert st.loss == loss


def test_bad_chunk_and_samples(paper):
    with pytest.raises(DsnCoreError, match='chunk'):
        run_montecarlo_chunked(paper, 3, chunk=0)
    with pytest.raises(DsnCoreError, match='samples'):
        run_montecarlo_chunked(paper, 3, chunk=1, samples=0)


def test_given_coefficients_are_the_ones_computed(paper, whole, monkeypatch):
    coefs = [tight_coefficients(paper, k + 1, max_steps=H) for k in range(len(paper.tasks))]
    given = run_montecarlo(paper, RUNS, seed=5, horizon=H, record_xhat=True,
                           coefficients=coefs)
    for name in PER_STEP + ('xhat', 'switch_times', 'steps'):
        assert _same(getattr(given, name), getattr(whole, name)), name
    with pytest.raises(DsnCoreError, match='one per task'):
        run_montecarlo(paper, 2, seed=5, horizon=H, coefficients=coefs[:1])
    # A chunked experiment computes them once, not per chunk.
    calls = []
    real = montecarlo.tight_coefficients
    monkeypatch.setattr(montecarlo, 'tight_coefficients',
                        lambda *a, **k: calls.append(a) or real(*a, **k))
    run_montecarlo_chunked(paper, 5, chunk=2, seed=5, horizon=60)
    assert len(calls) == len(paper.tasks)


def test_default_chunk_bounds_memory(paper):
    c = default_chunk(paper)
    assert 1 <= c <= 1000
    assert default_chunk(paper, 30000) < c        # a longer horizon: fewer runs at once
    assert default_chunk(paper, 10 ** 9) == 1


def test_corner_noise_is_at_its_bounds(paper):
    sc = with_noise(paper, 'corner')
    for spec in (sc.process_noise, sc.measurement_noise, sc.initial_error):
        assert spec.distribution == 'corner'
    assert sc.raw['noise']['process']['distribution'] == 'corner'
    assert paper.process_noise.distribution == 'uniform'      # the original is unchanged
    st = run_montecarlo_chunked(sc, 3, chunk=2, seed=1, horizon=450)
    assert st.violations() == {'estimation': 0, 'tracking': 0}
    assert 0 < st.max_error_over_bound['estimation'] <= 1


def test_cli_chunk_changes_no_output(tmp_path: Path, capsys):
    outs = []
    for chunk in ('1', '3'):
        out = tmp_path / f'c{chunk}'
        assert main(['montecarlo', str(PAPER), '--runs', '4', '--horizon', '450',
                     '--chunk', chunk, '--noise', 'corner', '--no-figures',
                     '--out', str(out)]) == 0
        outs.append(out)
    err = capsys.readouterr().err
    assert 'chunk 4/4' in err and 'chunk 2/2' in err
    a, b = (json.loads((o / 'summary.json').read_text()) for o in outs)
    assert (a['chunk'], b['chunk']) == (1, 3)
    assert a['noise'] == {'process': 'corner', 'measurement': 'corner',
                          'initial_error': 'corner'}
    for s in (a, b):
        del s['wall_seconds'], s['chunk']
    assert a == b
    for name in ('metrics.csv', 'switch_times.csv'):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes()
    with open(outs[0] / 'metrics.csv') as fh:
        assert len(list(csv.DictReader(fh))) == 450
