"""The figures of one run with message loss: the link raster's data, the PNGs, the CLI flag."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dsn_core.cli import main
from dsn_core.errors import RunFilesError
from dsn_core.faults import Fault
from dsn_core.figures import link_losses, LOSS_FIGURES, loss_figures, networks_in_force
from dsn_core.loss import RecordedReceipts
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory

from helpers import MIXED, PAPER

PNG = b'\x89PNG\r\n\x1a\n'
HORIZON = 260


@pytest.fixture(scope='module')
def lossy_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``dsn-nav simulate mixed --loss 0.2 --horizon 260 --figures``: one switch (t = 238)."""
    out = tmp_path_factory.mktemp('lossy')
    assert main(['simulate', str(MIXED), '--loss', '0.2', '--horizon', str(HORIZON),
                 '--window', '40', '--figures', '--out', str(out)]) == 0
    return out


def _raw_masks(run: Path) -> dict[int, np.ndarray]:
    """receipts.npz read without RecordedReceipts: step -> (L, N) masks."""
    with np.load(run / 'receipts.npz') as d:
        return {int(t): m[:int(L), :int(N)] for t, m, (L, N) in
                zip(d['t'], d['masks'], d['shape'], strict=True)}


def test_simulate_figures_writes_both_pngs(lossy_run: Path):
    s = json.loads((lossy_run / 'summary.json').read_text())
    assert s['switch_times'] and s['switch_times'][0] < HORIZON   # the raster shows a switch
    for name in LOSS_FIGURES:
        data = (lossy_run / name).read_bytes()
        assert data[:8] == PNG and len(data) > 10_000, name


def test_loss_figures_from_a_run_directory(lossy_run: Path, tmp_path: Path):
    made = loss_figures(lossy_run, tmp_path / 'figs')
    assert [p.name for p in made] == list(LOSS_FIGURES)
    assert all(p.read_bytes()[:8] == PNG for p in made)


def test_link_raster_counts_equal_an_independent_count_from_the_masks(lossy_run: Path):
    sc = load_scenario(MIXED)
    s = json.loads((lossy_run / 'summary.json').read_text())
    arrays = load_trajectory(lossy_run / 'trajectory.npz')
    with np.load(lossy_run / 'receipts.npz') as d:
        rec = RecordedReceipts.from_arrays({k: np.array(d[k]) for k in d.files})
    ll = link_losses(rec, networks_in_force(sc, arrays, rec))
    raw = _raw_masks(lossy_run)
    ts = s['switch_times'][0]

    def task_at(t: int) -> int:      # the consensus of a switch step runs over the next task
        return 1 + sum(1 for w in s['switch_times'] if w <= t)

    rng = np.random.default_rng(5)
    cells = [(t, int(rng.integers(0, 10_000))) for t in
             (1, ts - 1, ts, ts + 1, max(raw), *rng.choice(sorted(raw), 6).tolist())]
    for t, pick in cells:
        net = sc.task(task_at(t)).network
        pairs = [(i, j) for i in net.members for j in net.neighbours(i)]
        i, j = pairs[pick % len(pairs)]
        a, k = net.members.index(i), net.neighbours(i).index(j)
        want = sum(1 for rnd in range(net.L) if not (int(raw[t][rnd, a]) >> k) & 1)
        row = ll.links.index((net.name, i, j))
        col = int(np.flatnonzero(ll.steps == t)[0])
        assert ll.lost[row, col] == want, (t, i, j)
        others = [r for r, (name, _, _) in enumerate(ll.links) if name != net.name]
        assert np.all(np.isnan(ll.lost[others, col])), t
    # Every value: the lost count of the whole raster is the number of clear bits below each
    # member's degree, over every recorded mask.
    clear = 0
    for t, m in raw.items():
        net = sc.task(task_at(t)).network
        for a, i in enumerate(net.members):
            d = len(net.neighbours(i))
            clear += sum(d - bin(int(v) & ((1 << d) - 1)).count('1') for v in m[:, a])
    assert int(np.nansum(ll.lost)) == clear == int(ll.values_lost().sum())
    rate = clear / int(ll.values_sent().sum())
    assert 0.15 < rate < 0.25                     # p = 0.2, several thousand values


def test_loss_figures_need_the_receipts(tmp_path: Path):
    assert main(['simulate', str(MIXED), '--horizon', '5', '--out', str(tmp_path)]) == 0
    with pytest.raises(RunFilesError, match='receipts.npz'):
        loss_figures(tmp_path)


def test_simulate_figures_without_a_pattern_is_one_line_exit_2(tmp_path: Path, capsys):
    out = tmp_path / 'never'
    assert main(['simulate', str(MIXED), '--figures', '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('dsn-nav: error: --figures') and err.count('\n') == 1
    assert '--loss' in err and '--receipts' in err
    assert not out.exists()


def test_a_run_with_a_crash_fault_draws_the_survivors_network_from_its_redo_step(tmp_path):
    """`--fault 150:2` under loss: from the redo step 149 on the consensus ran over DSN 1
    without sensor 2 (the summary's faults say so), and the raster has a block of its own."""
    out = tmp_path / 'run'
    assert main(['simulate', str(PAPER), '--loss', '0.2', '--fault', '150:2', '--horizon', '200',
                 '--figures', '--out', str(out)]) == 0
    sc = load_scenario(PAPER)
    s = json.loads((out / 'summary.json').read_text())
    faults = [Fault.from_record(f) for f in s['faults']]
    arrays = load_trajectory(out / 'trajectory.npz')
    with np.load(out / 'receipts.npz') as d:
        rec = RecordedReceipts.from_arrays({k: np.array(d[k]) for k in d.files})
    nets = networks_in_force(sc, arrays, rec, faults)
    assert nets[148].name == 'dsn1' and nets[149].members == (1, 3, 4)
    ll = link_losses(rec, nets)
    blocks = {name for name, _, _ in ll.links}
    assert blocks == {'dsn1', nets[149].name}
    rows = [k for k, (name, _, _) in enumerate(ll.links) if name == 'dsn1']
    col = list(ll.steps).index(149)
    assert np.isnan(ll.lost[rows, col:]).all() and not np.isnan(ll.lost[rows, :col]).any()
    assert (out / 'links_lost.png').read_bytes()[:8] == PNG
