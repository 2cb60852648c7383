"""The paper's figures 3-6 from Monte Carlo results, the loss sweep, and the figures of one
run with message loss (matplotlib, Agg, PNG)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import io
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from PIL import Image  # noqa: E402

from dsn_core.errors import LossModelError, ReconfigurationError, RunFilesError  # noqa: E402
from dsn_core.faults import Fault, network_in_force  # noqa: E402
from dsn_core.loss import RecordedReceipts  # noqa: E402
from dsn_core.montecarlo import MonteCarloResult, MonteCarloStats  # noqa: E402
from dsn_core.scenario import load_scenario, Network, Scenario  # noqa: E402
from dsn_core.simulate import load_trajectory  # noqa: E402

Array = NDArray[np.float64]


def _save(fig: plt.Figure, path: Path, *, dpi: int = 120, palette: int | None = None) -> Path:
    """Write ``fig`` as a PNG and close it; ``palette``: as that many colours (Pillow's fast
    octree, no dithering), which keeps the noisy line and raster plots of long runs small."""
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    if palette is None:
        fig.savefig(path, dpi=dpi)
    else:
        buf = io.BytesIO()
        fig.savefig(buf, dpi=dpi, format='png')
        with Image.open(buf) as im:
            im.convert('RGB').quantize(colors=palette, method=Image.Quantize.FASTOCTREE,
                                       dither=Image.Dither.NONE).save(path, optimize=True)
    plt.close(fig)
    return path


def fig_errors(mc: MonteCarloResult | MonteCarloStats, path: Path) -> Path:
    """Fig. 3: ``mu(t)`` (max estimation error) and ``tau(t)`` (max tracking deviation)."""
    met = mc.metrics()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].semilogy(met['t'], met['mu'], lw=1)
    ax[0].set_ylabel(r'$\mu(t)$ = max estimation error')
    ax[1].semilogy(met['t'], met['tau'], lw=1, color='C1')
    ax[1].set_ylabel(r'$\tau(t)$ = max tracking deviation')
    ax[1].set_xlabel('t (steps)')
    ax[0].set_title(f'{mc.scenario.name}: {mc.runs} runs, bounds={mc.bounds}')
    for a in ax:
        a.grid(True, which='both', alpha=0.3)
    return _save(fig, path)


def fig_trajectory(mc: MonteCarloResult, path: Path, *, run: int = 0) -> Path:
    """Fig. 4: one run's position trajectory, the reference paths and the target balls."""
    sc = mc.scenario
    D = sc.task(1).D
    fig, ax = plt.subplots(figsize=(7, 7))
    if D.shape[0] == 2:
        x = mc.x[:, run]
        ok = ~np.isnan(x[:, 0])
        p = x[ok] @ D.T
        for task in sc.tasks:
            rp = task.reference.r @ task.D.T
            ax.plot(rp[:, 0], rp[:, 1], '--', lw=1, color='gray')
            circ = plt.Circle(tuple(task.center), task.radius, fill=False, color='C2')
            ax.add_patch(circ)
            ax.annotate(f'task {task.index}', tuple(task.center), ha='center')
        ax.plot(p[:, 0], p[:, 1], lw=1, color='C0', label=f'robot (seed {mc.seeds[run]})')
        for eta, ts in enumerate(mc.switch_times[run]):
            if ts > 0:
                q = mc.x[ts - 1, run] @ D.T
                ax.plot(q[0], q[1], 'o', color='C3', ms=5,
                        label='task switches' if eta == 0 else None)
        ax.plot(*(sc.start_position[:2]), 's', color='k', label='start')
        ax.set_aspect('equal')
        ax.legend(loc='best')
        ax.set_xlabel('position 1')
        ax.set_ylabel('position 2')
    ax.set_title(f'{sc.name}: trajectory and target sets')
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


def fig_trigger(mc: MonteCarloResult, path: Path, *, run: int = 0) -> Path:
    """Fig. 5: ``f(t)`` of one run with the switching instants and the radii ``R_eta``."""
    sc = mc.scenario
    f = mc.f[:, run]
    t = np.arange(1, f.size + 1)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(t, f, lw=1, label=f'f(t), seed {mc.seeds[run]} (bounds={mc.bounds})')
    eta = mc.eta[:, run]
    radius = np.array([sc.task(int(e)).radius if e > 0 else np.nan for e in eta])
    ax.semilogy(t, radius, color='C2', lw=1, label=r'$R_\eta$')
    for k, ts in enumerate(mc.switch_times[run]):
        if ts > 0:
            ax.axvline(ts, color='C3', ls=':', lw=1, label='switch' if k == 0 else None)
    ax.set_xlabel('t (steps)')
    ax.set_ylabel('f(t)')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(loc='best')
    ax.set_title(f'{sc.name}: event trigger')
    return _save(fig, path)


def fig_compare(curves: Mapping[str, Array], path: Path, *, scenario: Scenario,
                runs: int, diverged_above: float = 1e6) -> Path:
    """Fig. 6: average navigation error ``epsilon(t)`` of every method over task 1.

    A method whose error passes ``diverged_above`` is drawn up to the top of the axes and
    labelled 'diverges', so that it does not squash the others.
    """
    fig, ax = plt.subplots(figsize=(8, 4.5))
    finite = [e for e in curves.values() if np.all(np.isfinite(e)) and e.max() <= diverged_above]
    top = 30.0 * max(float(e.max()) for e in finite) if finite else None
    for name, eps in curves.items():
        label = name
        if not (np.all(np.isfinite(eps)) and eps.max() <= diverged_above):
            label = f'{name} (diverges: {eps[-1]:.1e} at t={eps.size})'
        ax.semilogy(np.arange(1, eps.size + 1), eps, lw=1.2, label=label)
    if top is not None:
        bottom = 0.3 * min(float(e[e > 0].min()) for e in finite)
        ax.set_ylim(bottom=bottom, top=top)
    ax.set_xlabel('t (steps)')
    ax.set_ylabel(r'$\epsilon(t)$ = mean $\|x - r\|$')
    ax.set_title(f'{scenario.name}: task 1, {runs} runs')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(loc='best')
    return _save(fig, path)


def fig_loss_sweep(result: Mapping[str, Any], path: Path) -> Path:
    """The loss sweep: success rate, switching delay, and what the certificate cost vs ``p``.

    ``result`` is :func:`dsn_core.sweep.loss_sweep`'s output. The right panel plots the
    measured bound violations and false target claims (both must be 0: they are counted, not
    assumed) and the steps without a certificate.
    """
    rows = result['rows']
    p = np.array([r['p'] for r in rows])
    fig, ax = plt.subplots(1, 3, figsize=(13, 4.2))
    ax[0].plot(p, [100 * r['success_rate'] for r in rows], 'o-', label='declared complete')
    ax[0].plot(p, [100 * r['verified_success_rate'] for r in rows], 's--', color='C2',
               label='complete, every task truly reached\nwhen declared')
    ax[0].set_ylabel('missions (%)')
    ax[0].legend(loc='lower left', fontsize=7)
    ax[0].set_ylim(-3, 103)
    ntask = len(rows[0]['delay'])
    for k in range(1, ntask + 1):
        key = f'task_{k}'

        def col(name: str, key: str = key) -> Array:
            return np.array([np.nan if r['delay'][key][name] is None else r['delay'][key][name]
                             for r in rows], dtype=float)

        mean, lo, hi = col('mean'), col('min'), col('max')
        shift = (k - (ntask + 1) / 2) * 0.004      # side by side, not on top of each other
        ax[1].errorbar(p + shift, mean, yerr=[mean - lo, hi - mean], fmt='o-', capsize=3,
                       color=f'C{k - 1}', label=f'task {k}: mean, bars min..max')
    ax[1].set_ylabel(r'switching delay $t_\eta(p) - t_\eta(0)$ (steps)')
    ax[1].legend(loc='best', fontsize=7)
    ax[2].plot(p, [r['violating_steps'] for r in rows], 'o-', color='C3',
               label='steps exceeding the bound')
    ax[2].plot(p, [r['false_target_claims']['steps'] for r in rows], 's--', color='C1',
               label='false target claims (steps)')
    ax[2].set_ylabel('count over all runs (must be 0)')
    ax[2].legend(loc='upper left', fontsize=7)
    tw = ax[2].twinx()
    tw.plot(p, [r.get('uncertified_steps', 0) for r in rows], 'd:', color='C7')
    tw.set_ylabel('steps without a certificate', color='C7')
    for a in ax:
        a.set_xlabel('loss probability p per value (receiver, sender, round)')
        a.grid(True, alpha=0.3)
    fig.suptitle(f"{result['scenario']}: {result['runs']} runs per p, alpha over the received "
                 f"values; bound certified for the realised pattern (window "
                 f"K = {result.get('window', '?')})", fontsize=10)
    return _save(fig, path)


def run_figures(scenario: Scenario, arrays: Mapping[str, Array], out: Path, *,
                title: str = '') -> list[Path]:
    """Figures of one run from its ``trajectory.npz`` arrays (``dsn-nav simulate``,
    ``scripts/launch.sh`` and ``dsn-nav replay analyze`` all call this, so a replayed run draws
    the very same pictures as the live one).

    Writes ``errors.png`` (the errors against their certified bounds), ``trajectory.png``
    (positions, references, target sets) and ``trigger.png`` (``f(t)`` against ``R_eta``) into
    ``out`` and returns their paths.
    """
    t = np.asarray(arrays['t'])
    made: list[Path] = []
    if t.size == 0:
        return made
    eta = np.asarray(arrays['eta'])
    switches = [int(t[k]) for k in range(t.size - 1) if eta[k + 1] != eta[k]]
    label = title or scenario.name

    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].semilogy(t, arrays['est_error'], lw=1, label=r'max$_i\,\|\hat x_i - x\|$')
    ax[0].semilogy(t, arrays['hbar_e'], lw=1, ls='--', label=r'bound $\bar h_e$')
    ax[1].semilogy(t, arrays['track_error'], lw=1, label=r'$\|x - r\|$')
    ax[1].semilogy(t, arrays['hbar_c'], lw=1, ls='--', label=r'bound $\bar h_c$')
    for a in ax:
        for s in switches:
            a.axvline(s, color='C3', ls=':', lw=1)
        a.grid(True, which='both', alpha=0.3)
        a.legend(loc='best')
    ax[1].set_xlabel('t (steps)')
    ax[0].set_title(f'{label}: errors and their bounds (dotted: switches)')
    made.append(_save(fig, out / 'errors.png'))

    D = scenario.task(1).D
    if D.shape[0] == 2:
        fig, axt = plt.subplots(figsize=(7, 7))
        for task in scenario.tasks:
            rp = task.reference.r @ task.D.T
            axt.plot(rp[:, 0], rp[:, 1], '--', lw=1, color='gray')
            axt.add_patch(plt.Circle(tuple(task.center), task.radius, fill=False, color='C2'))
            axt.annotate(f'task {task.index}', tuple(task.center), ha='center')
        p = np.asarray(arrays['x']) @ D.T
        axt.plot(p[:, 0], p[:, 1], lw=1, color='C0', label='robot')
        for k, s in enumerate(switches + ([int(t[-1])] if len(switches) < len(
                scenario.tasks) and eta[-1] == len(scenario.tasks) else [])):
            q = p[s - int(t[0])]
            axt.plot(q[0], q[1], 'o', color='C3', ms=5, label='switches' if k == 0 else None)
        axt.set_aspect('equal')
        axt.grid(True, alpha=0.3)
        axt.legend(loc='best')
        axt.set_title(f'{label}: trajectory and target sets')
        made.append(_save(fig, out / 'trajectory.png'))

    fig, axf = plt.subplots(figsize=(8, 4))
    axf.semilogy(t, arrays['f'], lw=1, label='f(t)')
    radius = np.array([scenario.task(int(e)).radius for e in eta])
    axf.semilogy(t, radius, color='C2', lw=1, label=r'$R_\eta$')
    for s in switches:
        axf.axvline(s, color='C3', ls=':', lw=1)
    axf.set_xlabel('t (steps)')
    axf.grid(True, which='both', alpha=0.3)
    axf.legend(loc='best')
    axf.set_title(f'{label}: event trigger (dotted: switches)')
    made.append(_save(fig, out / 'trigger.png'))
    return made


# ------------------------------------------------------------------------------------------
# One run with message loss: which links lost values when, and the error against the bound
# certified for the realised pattern (SPEC 5.6). Inputs are a run directory's files
# (summary.json, trajectory.npz, receipts.npz), as `dsn-nav simulate --loss P|--receipts`
# writes them, and as a real-time ROS run's analysis will.

#: The files :func:`loss_figures` writes.
LOSS_FIGURES = ('links_lost.png', 'error_vs_bound.png')
_LOSS_DPI = 100
_LOSS_PALETTE = 64


def switch_steps(arrays: Mapping[str, Array]) -> list[int]:
    """The steps ``t`` at which the trigger fired (``eta`` of ``t + 1`` differs from ``t``'s):
    the consensus of such a step already runs over the next task's network."""
    t = np.asarray(arrays['t'])
    eta = np.asarray(arrays['eta'])
    return [int(t[k]) for k in range(t.size - 1) if eta[k + 1] != eta[k]]


def networks_in_force(scenario: Scenario, arrays: Mapping[str, Array],
                      receipts: RecordedReceipts | None = None,
                      faults: Sequence[Fault] = ()) -> dict[int, Network]:
    """The network whose consensus ran at each recorded step ``t`` (``trajectory.npz`` rows).

    That is the task in force *after* the robot's decision at ``t``: the ``eta`` of step
    ``t + 1``, re-designed for the sensors dead by then (``faults``, the summary's:
    :func:`~dsn_core.faults.network_in_force`). For the last row, whose successor is not
    recorded, it is the row's own task, or the next one if only that fits the shape of the
    recorded masks (a switch at the last step). A step whose survivors could not go on has
    none.
    """
    t = np.asarray(arrays['t'])
    eta = np.asarray(arrays['eta'])
    out: dict[int, Network] = {}

    def put(step: int, e: int) -> None:
        try:
            out[step] = network_in_force(scenario, e, faults, step)
        except ReconfigurationError:
            out.pop(step, None)
    for k in range(t.size):
        put(int(t[k]), int(eta[k + 1] if k + 1 < t.size else eta[k]))
    if t.size and receipts is not None and int(t[-1]) in receipts.steps():
        last = int(t[-1])
        last_masks = dict(iter(receipts))[last]
        nxt = int(eta[-1]) + 1
        net = out.get(last)
        if net is not None and last_masks.shape != (net.L, net.size) \
                and nxt <= len(scenario.tasks):
            put(last, nxt)
    return out


@dataclass(frozen=True)
class LinkLosses:
    """Which directed links lost values at which step: the data of :func:`fig_links_lost`.

    Attributes
    ----------
    steps : (S,) int64
        Every step from the first to the last recorded one, ascending.
    links : tuple of (network name, receiver id, sender id)
        One per row: the networks in the order they were first in force, within a network
        receiver then sender ascending (the masks' member and bit order).
    lost : (links, S) float64
        ``lost[r, s]``: how many of the ``L`` consensus rounds of step ``steps[s]`` the value of
        the row's sender did not reach its receiver. NaN where the row's network was not in force
        at that step, or the step's masks are unknown (``known`` false).
    rounds : (links,) int64
        ``L`` of each row's network.
    known : (S,) bool
        Whether the masks of the step were recorded.
    """

    steps: NDArray[np.int64]
    links: tuple[tuple[str, int, int], ...]
    lost: Array
    rounds: NDArray[np.int64]
    known: NDArray[np.bool_]

    def values_lost(self) -> NDArray[np.int64]:
        """``(S,)``: values (receiver, sender, round) lost per step, over every link."""
        return np.nansum(self.lost, axis=0).astype(np.int64)

    def values_sent(self) -> NDArray[np.int64]:
        """``(S,)``: values sent per step (``L`` per link of the network in force; 0 where
        the masks are unknown)."""
        in_force = np.isfinite(self.lost)
        return (in_force * self.rounds[:, None]).sum(axis=0).astype(np.int64)

    def groups(self) -> list[tuple[str, int, int]]:
        """``(network name, first row, last row + 1)`` of each network's block of rows."""
        out: list[tuple[str, int, int]] = []
        for r, (name, _, _) in enumerate(self.links):
            if out and out[-1][0] == name:
                out[-1] = (name, out[-1][1], r + 1)
            else:
                out.append((name, r, r + 1))
        return out


def _link_slots(network: Network) -> tuple[list[tuple[int, int]], NDArray[np.int64],
                                          NDArray[np.uint64]]:
    """The directed links ``(receiver, sender)`` of ``network`` in mask order, with each
    one's member position (mask column) and bit number."""
    links: list[tuple[int, int]] = []
    col: list[int] = []
    bit: list[int] = []
    for a, i in enumerate(network.members):
        for k, j in enumerate(network.neighbours(i)):
            links.append((i, j))
            col.append(a)
            bit.append(k)
    return links, np.array(col, dtype=np.int64), np.array(bit, dtype=np.uint64)


def link_losses(receipts: RecordedReceipts, networks: Mapping[int, Network]) -> LinkLosses:
    """The ``(links x steps)`` lost-round counts of a run's masks (:class:`LinkLosses`).

    Parameters
    ----------
    receipts
        The run's masks by step (``receipts.npz``, :meth:`RecordedReceipts.from_arrays`).
    networks
        Step ``t`` -> the network in force for its consensus (:func:`networks_in_force`).
        Every recorded step needs one; the masks are checked against it.

    Returns
    -------
    LinkLosses
        Bit ``k`` of member ``a``'s mask in round ``l`` clear means member ``a`` did not
        receive its ``k``-th neighbour's (ascending id) round-``l`` value; the count of a cell
        is the number of rounds ``l = 1..L`` with the bit clear.
    """
    recorded = receipts.steps()
    steps = (np.arange(recorded[0], recorded[-1] + 1, dtype=np.int64) if recorded
             else np.zeros(0, dtype=np.int64))
    blocks: dict[str, tuple[int, Network]] = {}
    links: list[tuple[str, int, int]] = []
    rounds: list[int] = []
    for t in recorded:
        net = networks.get(t)
        if net is None:
            raise RunFilesError(f'receipts.npz: step {t} has masks but no network in force '
                                '(no trajectory row)')
        if net.name not in blocks:
            blocks[net.name] = (len(links), net)
            pairs, _, _ = _link_slots(net)
            links += [(net.name, i, j) for i, j in pairs]
            rounds += [net.L] * len(pairs)
    lost = np.full((len(links), steps.size), np.nan)
    known = np.zeros(steps.size, dtype=bool)
    tables: dict[str, tuple[int, NDArray[np.int64], NDArray[np.uint64]]] = {}
    for name, (base, net) in blocks.items():
        _, col, bit = _link_slots(net)
        tables[name] = (base, col, bit)
    for s, step in enumerate(steps.tolist()):
        net = networks.get(step)
        m = None if net is None else receipts.masks(net, step)
        if m is None or net is None:
            continue
        known[s] = True
        base, col, bit = tables[net.name]
        got = (m[:, col] >> bit) & np.uint64(1)                   # (L, links of net)
        lost[base:base + col.size, s] = net.L - got.sum(axis=0).astype(np.float64)
    return LinkLosses(steps=steps, links=tuple(links), lost=lost,
                      rounds=np.array(rounds, dtype=np.int64), known=known)


def pattern_label(summary: Mapping[str, Any]) -> str:
    """Which receipt pattern a run used, in words, from its ``summary.json``."""
    kind = summary.get('receipt_pattern')
    if kind == 'LossModel' or (kind is None and summary.get('loss_probability')):
        return (f"emulated i.i.d. loss p = {summary.get('loss_probability', 0):g} "
                f"(loss seed {summary.get('loss_seed', '?')})")
    if summary.get('transport') == 'ros2':
        return 'pattern recorded by the ROS run'
    return 'recorded receipt pattern (replayed)'


def _spans(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of the runs of True in ``mask``."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def fig_links_lost(ll: LinkLosses, path: Path, *, switches: list[int], title: str,
                   dpi: int = _LOSS_DPI) -> Path:
    """Which links lost values when: a ``(links x steps)`` raster and the values lost per step.

    Rows are directed links ``receiver <- sender`` grouped by the network in force; a cell is
    shaded by how many of the ``L`` rounds' values were lost (white: all arrived; grey: the
    link's network was not in force). Dotted lines: the task switches (the switch step's own
    consensus runs over the next network). The lower panel gives the values lost per step
    (all links, all rounds) and a 25-step running mean. The raster is an ``imshow`` image, one
    column per step, so it stays legible for long runs.
    """
    nrow, S = ll.lost.shape
    Lmax = int(ll.rounds.max()) if nrow else 1
    width = float(np.clip(4 + S / 110, 10, 18))
    height = 2.4 + 0.16 * nrow + 1.8
    # A narrow second column holds the colour bar, so both panels keep the same step axis.
    fig, grid = plt.subplots(2, 2, figsize=(width, height), squeeze=False,
                             layout='constrained',
                             gridspec_kw={'height_ratios': [max(0.16 * nrow, 1.0), 1.6],
                                          'width_ratios': [1, 0.012]})
    ax = grid[:, 0]
    ax[1].sharex(ax[0])
    ax[0].tick_params(labelbottom=False)
    grid[1, 1].axis('off')
    reds = plt.get_cmap('Reds')(np.linspace(0.3, 1.0, Lmax))
    cmap = matplotlib.colors.ListedColormap(np.vstack([[1, 1, 1, 1], reds])).with_extremes(
        bad='0.88')
    norm = matplotlib.colors.BoundaryNorm(np.arange(-0.5, Lmax + 1), cmap.N)
    x0, x1 = (float(ll.steps[0]) - 0.5, float(ll.steps[-1]) + 0.5) if S else (0.5, 1.5)
    im = ax[0].imshow(ll.lost if S else np.full((max(nrow, 1), 1), np.nan), aspect='auto',
                      interpolation='nearest', cmap=cmap, norm=norm,
                      extent=(x0, x1, max(nrow, 1) - 0.5, -0.5))
    ax[0].set_yticks(range(nrow), [f'{i} \u2190 {j}' for _, i, j in ll.links],
                     fontsize=7 if nrow <= 30 else 5)
    for name, a, b in ll.groups():
        if a:
            ax[0].axhline(a - 0.5, color='k', lw=0.8)
        ax[0].text(1.004, (a + b - 1) / 2, name, transform=ax[0].get_yaxis_transform(),
                   va='center', ha='left', fontsize=8, rotation=90)
    ax[0].set_ylabel('directed link receiver \u2190 sender')
    cb = fig.colorbar(im, cax=grid[0, 1], ticks=range(Lmax + 1))
    cb.set_label('rounds lost (of L)', fontsize=8)
    lost = ll.values_lost()
    sent = ll.values_sent()
    total, total_sent = int(lost.sum()), int(sent.sum())
    edges = np.concatenate((ll.steps - 0.5, [x1])) if S else np.array([x0, x1])
    ax[1].stairs(lost if S else np.zeros(1), edges, fill=True, color='C3', alpha=0.45,
                 label='values lost at the step')
    if S >= 25:
        box = np.ones(25)
        run = (np.convolve(lost, box, mode='same')
               / np.convolve(np.ones(S), box, mode='same'))       # shorter windows at the ends
        ax[1].plot(ll.steps, run, color='k', lw=1, label='25-step running mean')
    for a, b in _spans(~ll.known):
        ax[1].axvspan(x0 + a, x0 + b, color='0.5', alpha=0.5, lw=0)
    ax[1].set_ylabel('values lost\n(all links, rounds)')
    ax[1].set_xlabel('step t')
    ax[1].set_ylim(bottom=0)
    ax[1].legend(loc='upper right', fontsize=7)
    rate = total / total_sent if total_sent else float('nan')
    ax[1].set_title(f'{total} of {total_sent} values lost ({100 * rate:.1f} %) over '
                    f'{int(ll.known.sum())} steps with masks'
                    + (f'; {int((~ll.known).sum())} steps without masks (grey)'
                       if (~ll.known).any() else ''), fontsize=9)
    for a in ax:
        for s in switches:
            a.axvline(s - 0.5, color='C0', ls=':', lw=1.2)
    ax[0].set_xlim(x0, x1)
    ax[0].set_title(f'{title}\nwhich links lost values when (dotted: task switches)',
                    fontsize=10)
    return _save(fig, path, dpi=dpi, palette=_LOSS_PALETTE)


def fig_error_vs_bound(arrays: Mapping[str, Array], path: Path, *, title: str,
                       dpi: int = _LOSS_DPI) -> Path:
    """The errors against the bounds certified for the realised receipt pattern (log y).

    Top: ``max_i ||x_hat_i - x||`` (``est_error``) and ``h_bar_e``; bottom: ``||x - r||``
    (``track_error``) and ``h_bar_c``, both against ``t``. Steps whose bound is not finite
    (no certificate, SPEC 5.6) are shaded; a step where an error exceeds its bound (none is
    allowed) is marked with a red cross. Dotted lines: the task switches.
    """
    t = np.asarray(arrays['t'])
    switches = switch_steps(arrays)
    fig, ax = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True, layout='constrained')
    pairs = (('est_error', 'hbar_e', r'max$_i\,\|\hat x_i - x\|$', r'bound $\bar h_e$'),
             ('track_error', 'hbar_c', r'$\|x - r\|$', r'bound $\bar h_c$'))
    for a, (ek, bk, elab, blab) in zip(ax, pairs, strict=True):
        err = np.asarray(arrays[ek], dtype=float)
        bnd = np.asarray(arrays[bk], dtype=float)
        fin = np.isfinite(bnd)
        ratio = np.where(fin, err / np.where(fin & (bnd > 0), bnd, np.inf), -np.inf)
        k = int(np.argmax(ratio))
        worst = (f'max error/bound {ratio[k]:.3g} at t = {int(t[k])}' if fin.any()
                 else 'never finite')
        over = fin & (err > bnd)
        a.semilogy(t, err, lw=1, color='C0', label=elab)
        a.semilogy(t, np.where(fin, bnd, np.nan), lw=1, ls='--', color='C1',
                   label=f'{blab} ({worst})')
        for lo, hi in _spans(~fin):
            a.axvspan(t[lo] - 0.5, t[hi - 1] + 0.5, color='0.6', alpha=0.4, lw=0)
        if (~fin).any():
            a.axvspan(np.nan, np.nan, color='0.6', alpha=0.4,
                      label=f'no certificate ({int((~fin).sum())} steps)')
        if over.any():
            a.semilogy(t[over], err[over], 'x', color='r', ms=5,
                       label=f'error above bound ({int(over.sum())} steps)')
        for s in switches:
            a.axvline(s, color='C3', ls=':', lw=1)
        a.grid(True, which='both', alpha=0.3)
        a.legend(loc='upper right', fontsize=8)
    ax[1].set_xlabel('t (steps)')
    ax[0].set_title(f'{title}\nerrors against the bounds certified for the realised pattern '
                    '(dotted: switches)', fontsize=10)
    return _save(fig, path, dpi=dpi, palette=_LOSS_PALETTE)


def _read_run(run_dir: Path) -> tuple[dict[str, Any], dict[str, Array], RecordedReceipts]:
    """``summary.json``, ``trajectory.npz`` and ``receipts.npz`` of a run directory."""
    files = {name: run_dir / name for name in ('summary.json', 'trajectory.npz',
                                                'receipts.npz')}
    missing = [n for n, p in files.items() if not p.is_file()]
    if missing:
        why = (' (a run without a receipt pattern: simulate with --loss P or --receipts NPZ)'
               if missing == ['receipts.npz'] else '')
        raise RunFilesError(f'{run_dir}: no {", ".join(missing)}{why}')
    try:
        summary = json.loads(files['summary.json'].read_text(encoding='utf-8'))
        arrays = load_trajectory(files['trajectory.npz'])
        with np.load(files['receipts.npz']) as data:
            receipts = RecordedReceipts.from_arrays({k: np.array(data[k]) for k in data.files})
    except (OSError, ValueError, KeyError) as exc:
        raise RunFilesError(f'{run_dir}: unreadable run files ({exc})') from None
    return summary, arrays, receipts


def loss_figures(run_dir: Path | str, out_dir: Path | str | None = None, *,
                 scenario: Scenario | None = None) -> list[Path]:
    """Draw ``links_lost.png`` (:func:`fig_links_lost`) and ``error_vs_bound.png``
    (:func:`fig_error_vs_bound`) of a run with a receipt pattern.

    Parameters
    ----------
    run_dir
        A run directory with ``summary.json``, ``trajectory.npz`` and ``receipts.npz``
        (``dsn-nav simulate --loss P|--receipts NPZ --out DIR``).
    out_dir
        Where to write the figures (default: ``run_dir``).
    scenario
        The run's scenario (default: loaded from the summary's ``scenario_file``).

    Raises
    ------
    RunFilesError
        A file is missing or does not fit (e.g. no ``receipts.npz``, masks of a step that do
        not fit the network of its task).
    """
    run = Path(run_dir)
    out = run if out_dir is None else Path(out_dir)
    summary, arrays, receipts = _read_run(run)
    if scenario is None:
        scenario = load_scenario(Path(summary['scenario_file']))
    title = (f"{summary.get('scenario', scenario.name)} seed {summary.get('seed', '?')} "
             f"({summary.get('bounds', '?')} bounds, window K = {summary.get('window', '?')}): "
             f'{pattern_label(summary)}')
    try:
        # A fault that stopped the mission (no redo step) changed no network.
        faults = [Fault.from_record(f) for f in summary.get('faults') or ()
                  if f.get('redo') is not None]
        ll = link_losses(receipts, networks_in_force(scenario, arrays, receipts, faults))
    except LossModelError as exc:
        raise RunFilesError(f'{run}: receipts.npz does not fit the run ({exc})') from None
    out.mkdir(parents=True, exist_ok=True)
    return [fig_links_lost(ll, out / LOSS_FIGURES[0], switches=switch_steps(arrays),
                           title=title),
            fig_error_vs_bound(arrays, out / LOSS_FIGURES[1], title=title)]
