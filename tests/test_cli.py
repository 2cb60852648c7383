"""The dsn-nav command line: outputs, formats and one-line errors with exit status 2."""

from __future__ import annotations

import argparse
import csv
import itertools
import json
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest

from dsn_core.cli import build_parser, main
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate, TRAJECTORY_FIELDS

from helpers import MIXED, PAPER, REPO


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
    (['montecarlo', str(PAPER), '--chunk', '0'], '--chunk'),
    (['montecarlo', str(PAPER), '--chunk', 'x'], '--chunk'),
    (['montecarlo', str(PAPER), '--noise', 'gauss'], '--noise'),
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


def _actions(parser: argparse.ArgumentParser, prog: str = 'dsn-nav'):
    """``(prog, action)`` for every argparse action of ``parser`` and of its subparsers."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _actions(child, f'{prog} {name}')
        else:
            yield prog, action


def test_every_option_says_what_it_does():
    """``--help`` of every subcommand (plugins included) explains every argument, and every
    option with a default states it."""
    actions = list(_actions(build_parser()))
    assert {p for p, _ in actions} >= {'dsn-nav certify', 'dsn-nav simulate',
                                       'dsn-nav montecarlo', 'dsn-nav compare',
                                       'dsn-nav losssweep', 'dsn-nav replay play'}
    for prog, a in actions:
        name = '/'.join(a.option_strings) or a.dest
        assert a.help and a.help.strip(), f'{prog} {name}: no help text'
        if a.option_strings and a.default not in (None, False, [], argparse.SUPPRESS):
            assert 'default' in a.help, f'{prog} {name}: the help does not say the default'


def test_launch_help_lists_every_option():
    """Every option ``scripts/launch.sh`` parses is explained in its ``--help``."""
    script = REPO / 'scripts' / 'launch.sh'
    options = set(re.findall(r'^\s+((?:-h \| )?--[a-z-]+)\)', script.read_text(), re.M))
    assert '--foxglove' in options and '--seed' in options
    proc = subprocess.run(['bash', str(script), '--help'], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    for option in options:
        flag = option.split(' | ')[-1]
        at = [i for i, ln in enumerate(lines) if ln.split()[:1] == [flag]]
        assert at, f'launch.sh --help does not explain {flag}'
        block = [lines[at[0]]]  # the option's line and its indented continuation lines
        block += itertools.takewhile(lambda ln: ln.startswith(' ' * 8), lines[at[0] + 1:])
        assert len(' '.join(block).split()) > 3, f'launch.sh --help: {flag} has no text'
