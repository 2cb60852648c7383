"""Issue 13: a run on an overloaded machine is not taken for dead (the suite's short version of
``scripts/stress.sh``; the 20-run version is in docs/RELIABILITY.md)."""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import time

import pytest

from helpers import assert_no_node_left, node_pids, REPO, wait_for_run_start

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STRESS = REPO / 'scripts' / 'stress.sh'


def _burners() -> list[int]:
    """Pids of busy loops like the stress run's (any left behind is a bug)."""
    out = subprocess.run(['pgrep', '-f', 'while True: pass'], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


@pytest.mark.timeout(600)
def test_a_seed_mission_beside_four_burners_completes_bit_for_bit(tmp_path, ros_domain_id):
    env = {**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)}
    res = subprocess.run(['bash', str(STRESS), '--runs', '1', '--burners', '4', '--out',
                          str(tmp_path / 'stress')], capture_output=True, text=True,
                         timeout=580, env=env)
    lines = res.stdout.strip().splitlines()
    assert res.returncode == 0, res.stdout + res.stderr
    got = json.loads(lines[-1])
    assert got['runs'] == got['completed'] == got['bit_for_bit'] == 1, got
    assert got['false_deaths'] == 0 and got['burners'] == 4, got
    assert any('run 1/1: exit 0, completed True, bit for bit True' in x for x in lines), lines
    assert _burners() == []


@pytest.mark.timeout(300)
def test_sigterm_stops_the_stress_run_and_leaves_nothing_behind(tmp_path):
    out = tmp_path / 'stress'
    proc = subprocess.Popen(['bash', str(STRESS), '--runs', '3', '--burners', '2', '--out',
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / 'run_1' / 'logs').is_dir():
            assert time.monotonic() < deadline and proc.poll() is None, 'run 1 never started'
            time.sleep(0.2)
        wait_for_run_start(proc, out / 'run_1')
        nodes = node_pids(out / 'run_1')
        os.kill(proc.pid, signal.SIGTERM)
        rc = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert rc == 128 + signal.SIGTERM, proc.stdout.read() if proc.stdout else ''
    assert_no_node_left(nodes)
    assert _burners() == []
    assert not (out / 'run_2').exists()
    assert Path(out / 'run_1' / 'bag' / 'metadata.yaml').is_file()  # finalized on the way out


def test_a_kill_round_reports_each_case_and_the_printed_detections(tmp_path):
    """``--kill-tests``: the outcome of every case comes from pytest's own report, the
    detection times from what the tests print (a stand-in test file, not the 14 missions)."""
    from dsn_system.stress import kill_round

    tests = tmp_path / 'test_stand_in.py'
    tests.write_text(
        'import pytest\n'
        'def test_found():\n'
        "    print('\\n[fault] SIGKILL sensor_2: found while waiting, detected after 0.912 s')\n"
        'def test_also_found():\n'
        "    print('\\n[fault] kill robot: stopped; detected after 1.250 s')\n"
        'def test_a_false_death():\n'
        '    assert False, "taken for dead"\n'
        "@pytest.mark.skip(reason='a skip is not a pass')\n"
        'def test_skipped():\n'
        '    pass\n', encoding='utf-8')
    r = kill_round(tests, tmp_path / 'r.xml', tmp_path / 'r.log', timeout=120)
    assert r.rc == 1 and r.cases == 4 and r.passed == 2, (tmp_path / 'r.log').read_text()
    assert sorted(r.failed) == ['test_a_false_death', 'test_skipped']
    assert r.detections == [0.912, 1.25]


def test_kill_tests_needs_a_count_of_rounds():
    res = subprocess.run(['bash', str(STRESS), '--kill-tests', '-1'], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        'stress.sh: error: --runs must be >= 1, --kill-tests >= 0, --burners >= 0 and '
        '--timeout > 0']
