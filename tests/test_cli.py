"""The dsn-nav command line: outputs, formats and one-line errors with exit status 2."""

from __future__ import annotations

import csv
import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from dsn_core.cli import main
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate, TRAJECTORY_FIELDS

from helpers import MIXED, PAPER


def test_certify_json_has_the_promised_keys(capsys):
    assert main(['certify', str(PAPER), '--json']) == 0
    rep = json.loads(capsys.readouterr().out)
    assert len(rep['tasks']) == 3
    for t in rep['tasks']:
        for key in ('required_L', 'configured_L', 'tight_h_e_steady', 'tight_h_c_steady',
                    'paper_h_e_steady', 'running_time_bound'):
            assert key in t
        assert t['configured_L'] == 5 and t['required_L'] > 5
        assert 0 < t['tight_h_e_steady'] < t['paper_h_e_steady']
        assert set(t['running_time_bound']) == {'tight', 'paper', 'oracle'}
        assert t['running_time_bound']['paper'] is None      # infeasible
        assert t['running_time_bound']['tight'] >= t['dwell']


def test_certify_text(capsys):
    assert main(['certify', str(MIXED)]) == 0
    out = capsys.readouterr().out
    assert 'task 2: network star' in out and 'required L' in out


def test_simulate_writes_summary_and_trajectory(tmp_path: Path, capsys):
    out = tmp_path / 'run'
    assert main(['simulate', str(MIXED), '--seed', '7', '--out', str(out)]) == 0
    s = json.loads((out / 'summary.json').read_text())
    for key in ('scenario', 'seed', 'bounds', 'mission_complete', 'tasks_accomplished',
                'switch_times', 'steps', 'max_estimation_error', 'max_tracking_error',
                'bound_violations'):
        assert key in s
    assert s['mission_complete'] and s['seed'] == 7 and s['bound_violations'] == 0
    traj = load_trajectory(out / 'trajectory.npz')
    assert set(TRAJECTORY_FIELDS) <= set(traj)
    ref = simulate(load_scenario(MIXED), 7).arrays
    for k in ref:
        np.testing.assert_array_equal(traj[k], ref[k])
    assert traj['t'][0] == 1 and traj['t'][-1] == s['steps'] == s['switch_times'][-1]
    for name in ('errors.png', 'trajectory.png', 'trigger.png'):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_montecarlo_writes_metrics_and_figures(tmp_path: Path, capsys):
    out = tmp_path / 'mc'
    assert main(['montecarlo', str(MIXED), '--runs', '4', '--out', str(out)]) == 0
    s = json.loads((out / 'summary.json').read_text())
    assert s['runs'] == 4 and s['success_rate'] == 1.0 and s['bound_violations'] == 0
    with open(out / 'metrics.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert set(rows[0]) >= {'t', 'mu', 'tau', 'epsilon', 'f_mean'}
    assert float(rows[0]['mu']) > 0
    for name in ('fig3_errors.png', 'fig4_trajectory.png', 'fig5_trigger.png'):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_compare_writes_the_curves(tmp_path: Path, capsys):
    pytest.importorskip('dsn_core.baselines')
    out = tmp_path / 'cmp'
    assert main(['compare', str(PAPER), '--runs', '3', '--steps', '50', '--out', str(out)]) == 0
    with open(out / 'compare.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 50
    assert {'ours', 'CKFFC', 'CSGEFC', 'reference input'} <= set(rows[0])
    assert (out / 'fig6_compare.png').exists()


@pytest.mark.parametrize('argv,words', [
    (['certify', 'no/such.yaml'], 'cannot read'),
    (['simulate', str(PAPER), '--seed', 'x'], '--seed'),
    (['simulate', str(PAPER), '--bounds', 'loose'], '--bounds'),
    (['montecarlo', str(PAPER), '--runs', '0'], '--runs'),
    (['frobnicate'], 'invalid choice'),
    ([], 'required'),
])
def test_bad_input_is_one_line_exit_2(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('dsn-nav: error: ')
    assert words in err
    assert err.count('\n') == 1


def test_invalid_scenario_and_bad_out_dir(tmp_path: Path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(PAPER.read_text().replace('radius: 5', 'radius: -5'))
    assert main(['certify', str(bad)]) == 2
    err = capsys.readouterr().err
    assert 'tasks[0].radius' in err and err.count('\n') == 1
    blocker = tmp_path / 'file'
    blocker.write_text('')
    assert main(['simulate', str(PAPER), '--out', str(blocker), '--horizon', '5']) == 2
    assert 'not a directory' in capsys.readouterr().err


def test_console_script_never_prints_a_traceback(tmp_path: Path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: x\nplant: {A: [[nan]]}\n')
    proc = subprocess.run([sys.executable, '-m', 'dsn_core.cli', 'certify', str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr
    assert proc.stderr.startswith('dsn-nav: error: ')
