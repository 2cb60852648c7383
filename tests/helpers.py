"""Shared helpers of the test suite (scenario files and mutated copies)."""

from __future__ import annotations

from collections.abc import Callable
import copy
import json
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Any

import numpy as np
import yaml

from dsn_bag.recorder_node import FIRST_ROW_LOG
from dsn_core.scenario import Scenario, scenario_from_dict

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / 'scenarios'
PAPER = SCENARIOS / 'paper.yaml'
MIXED = SCENARIOS / 'mixed.yaml'
LAUNCH = REPO / 'scripts' / 'launch.sh'


def raw(path: Path = PAPER) -> dict[str, Any]:
    """The YAML of a shipped scenario as a dictionary (a fresh deep copy)."""
    return copy.deepcopy(yaml.safe_load(path.read_text(encoding='utf-8')))


def long_mission(tmp_path: Path, dwell: int = 1500) -> Path:
    """The seed scenario with task 3 held for ``dwell`` steps (2531 steps in all at 1500),
    written to ``tmp_path``: a run of the seed itself is over in about a second in one
    process and six across processes, too soon for a client to connect or an intruder to
    attack while it goes on."""
    d = raw(PAPER)
    d['tasks'][-1]['dwell'] = dwell
    d['horizon'] = max(d['horizon'], 1100 + dwell)
    path = tmp_path / 'paper_long.yaml'
    path.write_text(yaml.safe_dump(d, sort_keys=False), encoding='utf-8')
    return path


def variant(path: Path = PAPER, **noise: str) -> Scenario:
    """A shipped scenario with the noise distributions replaced, e.g. ``process='corner'``."""
    d = raw(path)
    for key, dist in noise.items():
        d['noise'][key]['distribution'] = dist
    return scenario_from_dict(d, source=f'{path.name}+{noise}')


def assert_close(a: Any, b: Any, rtol: float = 1e-9) -> None:
    """``a == b`` to ``rtol`` relative to ``max(1, max|a|)``, with NaN in the same places."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    scale = max(1.0, float(np.max(np.abs(a[ok])))) if ok.any() else 1.0
    err = float(np.max(np.abs(a[ok] - b[ok]))) if ok.any() else 0.0
    assert err <= rtol * scale, (err, scale)


def launch(*args: str) -> subprocess.Popen[str]:
    """Start ``scripts/launch.sh ARGS`` in its own session (output captured, text)."""
    return subprocess.Popen(['bash', str(LAUNCH), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def finish(proc: subprocess.Popen[str], timeout: float) -> tuple[int, str]:
    """Wait for ``proc``; kill its whole session if it outlives ``timeout``.

    Returns the exit status and the captured output.
    """
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, out


def slow_task_1(victims: tuple[str, ...] | list[str] = ()) -> tuple[str, str]:
    """launch.sh arguments that make the seed's lock-step task 1 (406 steps of 5 rounds) take
    at least 6 s whatever the machine: a sensor of DSN 1 that is not a victim sends its
    consensus values 3 ms late (the run is the same, bit for bit). A kill, pause or link cut
    1 s into the run is then in task 1 and found there. A fast machine ran task 1 in 1.7 s
    (237 steps/s) and a grouped run the whole mission in 1.8 s, so a death found about 1.1 s
    after the kill came after the switch, or after the end."""
    slow = next(i for i in (2, 1) if f'sensor_{i}' not in victims)
    return '--slow', f'{slow}:0.003'


def launch_during(out: Path, act: Callable[[subprocess.Popen[str]], object], *args: str,
                  after: float = 0.0, timeout: float = 240.0,
                  start_timeout: float = 90.0) -> tuple[int, str]:
    """Run ``scripts/launch.sh ARGS --out OUT``; ``after`` seconds past the recorder's first
    complete step, call ``act(proc)`` (kill a node, cut a link, signal the launch); wait for
    the end, killing the whole session if it outlives ``timeout``. Returns the exit status
    and the output."""
    proc = launch(*args, '--out', str(out))
    try:
        wait_for_run_start(proc, out, timeout=start_timeout, recorded=True)
        time.sleep(after)
        act(proc)
    finally:
        rc, log = finish(proc, timeout=timeout)
    return rc, log


def wait_for_run_start(proc: subprocess.Popen[str], out: Path, *, timeout: float = 90.0,
                       recorded: bool = False) -> None:
    """Block until the launch.sh run in ``out`` has started its first step (the plant logs
    'start of the run' once every node matched and the barrier released them; under load that
    can take seconds after the plant itself matched) or, with ``recorded``, until the
    recorder holds the first complete step (so that a run stopped now has a row to keep)."""
    deadline = time.monotonic() + timeout
    log, line = (out / 'logs' / 'recorder.log', FIRST_ROW_LOG) if recorded else \
        (out / 'logs' / 'plant.log', 'start of the run')
    while not log.exists() or line not in log.read_text():
        assert time.monotonic() < deadline, f'the run never started ({line!r} not in {log})'
        assert proc.poll() is None, proc.communicate()[0]
        time.sleep(0.2)


def node_pids(out: Path) -> dict[str, int]:
    """Node name -> pid of the launch.sh run in ``out`` (its ``nodes.json``)."""
    nodes = json.loads((out / 'nodes.json').read_text(encoding='utf-8'))
    return {name: int(d['pid']) for name, d in nodes.items()}


def assert_no_node_left(nodes: dict[str, int]) -> None:
    """Every pid of a launch.sh run's nodes.json is gone (or a zombie)."""
    alive = []
    for name, pid in nodes.items():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        stat = Path(f'/proc/{pid}/stat').read_text().split()[2] if Path(
            f'/proc/{pid}/stat').exists() else 'X'
        if stat != 'Z':
            alive.append(name)
    assert not alive, f'still running after launch.sh ended: {alive}'


def fast_overflow() -> dict[str, Any]:
    """A 4-sensor ring at L = 1 with the seed's velocity pole x10: its estimates and state
    overflow within ~170 steps (the seed's own 4-ring is unstable at L = 1 too); simulate
    stops it at step 164 ('the norm of the true state x is not finite')."""
    d = ring(4, L=1, horizon=400)
    d['plant']['A'][1][1] *= 10
    return d


def ring(sensors: int, *, L: int = 5, horizon: int | None = None) -> dict[str, Any]:
    """The seed scenario with one ``sensors``-sensor ring network used by every task (issue 13):
    the seed's plant, noise, observer poles and tasks; odd ids measure ``p_x``, even ``p_y``
    (as in the seed); the ring runs 1-2-...-N-1, sensor N reports."""
    d = raw(PAPER)
    net = dict(d['networks'][0])
    ids = list(range(1, sensors + 1))
    d['sensors'] = [{'id': i, 'C': [[1, 0, 0, 0]] if i % 2 else [[0, 0, 1, 0]]} for i in ids]
    net.update(name=f'ring{sensors}', members=ids, reporting=sensors, L=L,
               edges=[[i, i % sensors + 1] for i in ids])
    d['networks'] = [net]
    for task in d['tasks']:
        task['network'] = net['name']
    if horizon is not None:
        d['horizon'] = horizon
    return d
