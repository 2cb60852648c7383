"""Stability of a task's tight error system in the rounds per step ``L`` (SPEC 5.2, issue 13).

Within task ``eta`` the errors evolve as ``z(m+1) = Psi(L) z(m) + J_v V(m) + J_w w(m)``
(:func:`dsn_core.bounds.error_system`), where ``Psi(L)`` holds ``W_L = (I - alpha Lap)^L``.
``Psi(L)`` Schur stable (spectral radius ``rho < 1``) is necessary for the estimation errors to
stay bounded and for the tight bounds to settle; at ``rho >= 1`` the estimates diverge and the
bounds grow without limit, so the trigger never fires. As ``L -> inf``, ``W_L -> 1 1^T / N`` and
the eigenvalues of ``Psi`` tend to those of ``A - G C`` (the observer poles) and ``A + B K``
(the controller poles), so enough rounds always stabilise it, but the number needed grows with
the network: the per-sensor gains are ``N`` times a block of the collective gain, and the
consensus contracts disagreement only by ``lambda_c^L``.

``rho(Psi(L))`` need not be monotone in ``L``: every search here scans ``L = 1, 2, ...`` in
order, so the ``L`` it reports is the smallest in the range, not a bisection's guess.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
import warnings

import numpy as np

from dsn_core import design
from dsn_core.bounds import Array, error_system, tight_coefficients
from dsn_core.errors import UnstableErrorSystemWarning
from dsn_core.scenario import Network, Scenario

#: Default end of the search over ``L`` (rounds per step).
DEFAULT_L_MAX = 200
#: Largest ``Psi`` (rows) whose smallest stable ``L`` loading searches for the warning: a scan
#: of ``L = 1..200`` then takes well under a second (one ``52 x 52`` eigenvalue problem, the
#: 12-sensor ring, takes about 0.2 ms; a ``404 x 404`` one, the 100-sensor ring, 0.10-0.13 s
#: of CPU with one BLAS thread, so 20-26 s for the scan, and 5-10x that with OpenBLAS's
#: threads on a loaded machine: docs/PERFORMANCE.md). Larger networks are searched by
#: ``dsn-nav certify``.
LOAD_SEARCH_MAX_DIM = 160
#: :func:`clearly_unstable`: the smallest ``Psi`` (rows) it screens (below, the dense
#: eigenvalues take a few milliseconds), the Ritz values it asks ARPACK for, ARPACK's
#: tolerance and iteration limit, how far outside the unit circle a Ritz value must lie, and
#: the largest residual, relative to ``||Psi||_F``, that it accepts.
SCREEN_MIN_DIM = 160
SCREEN_RITZ = 2
SCREEN_TOL = 1e-12
SCREEN_MAXITER = 2000
SCREEN_GAP = 1e-3
SCREEN_RESIDUAL = 1e-10


def with_rounds(network: Network, L: int) -> Network:
    """``network`` with ``L`` consensus rounds per step (gains and ``alpha`` unchanged)."""
    return dataclasses.replace(network, L=L)


def is_stable(rho: float) -> bool:
    """``rho < 1`` with the margin of :func:`dsn_core.design.is_schur`."""
    return rho < 1.0 - design.STABILITY_MARGIN


@np.errstate(over='ignore', invalid='ignore')  # an overflowing Psi: +inf entries, _radius
def _psi(scenario: Scenario, eta: int, L: int | None) -> Array:
    """``Psi`` of task ``eta`` with ``L`` rounds per step (``None``: the configured ``L``)."""
    net = scenario.task(eta).network
    return error_system(scenario, eta, net if L is None else with_rounds(net, L)).psi()


@np.errstate(over='ignore', invalid='ignore')  # an overflowing Psi is +inf, below
def _radius(Psi: Array) -> float:
    """``rho(Psi)``; ``+inf`` when ``Psi`` itself overflowed."""
    return design.spectral_radius(Psi) if np.isfinite(Psi).all() else math.inf


def psi_spectral_radius(scenario: Scenario, eta: int, L: int | None = None) -> float:
    """``rho(Psi)`` of task ``eta`` with ``L`` rounds per step (default: the configured ``L``);
    ``+inf`` when ``Psi`` itself overflows (gains of a valid but extreme scenario)."""
    return _radius(_psi(scenario, eta, L))


@np.errstate(over='ignore', invalid='ignore')  # an overflowing Psi is not screened, below
def clearly_unstable(Psi: Array) -> bool:
    """Whether a task's ``Psi`` (at some ``L``) is shown unstable by a few of its largest
    eigenvalues (ARPACK, from a fixed start vector), so that the dense eigenvalue problem of
    :func:`psi_spectral_radius` can be skipped in a search: only for ``Psi`` of at least
    :data:`SCREEN_MIN_DIM` rows, and only when a Ritz pair ``(theta, x)`` has
    ``|theta| >= 1 + SCREEN_GAP`` with a residual ``||Psi x - theta x|| / ||x||`` at most
    ``SCREEN_RESIDUAL * ||Psi||_F``.

    Such a ``theta`` is an exact eigenvalue of ``Psi + E`` with ``||E||_2`` equal to that
    residual: the same kind of guarantee as the dense eigenvalues, which are exact for a
    perturbation of about ``1e-16 ||Psi||``. An eigenvalue that a perturbation of
    ``1e-10 ||Psi||_F`` could move below ``1 - STABILITY_MARGIN`` from ``1 + SCREEN_GAP``
    would be as uncertain in the dense answer. Anything else (no convergence, a small or
    non-finite ``Psi``, a Ritz value near the unit circle) returns ``False``: the dense
    problem decides, so a search with the screen finds what one without it finds.
    """
    if Psi.shape[0] < SCREEN_MIN_DIM or not np.isfinite(Psi).all():
        return False
    from scipy.sparse.linalg import ArpackError, ArpackNoConvergence, eigs  # ~0.2 s, once
    v0 = np.random.default_rng(0).standard_normal(Psi.shape[0])
    try:
        vals, vecs = eigs(Psi, k=SCREEN_RITZ, which='LM', v0=v0, tol=SCREEN_TOL,
                          maxiter=SCREEN_MAXITER)
    except (ArpackError, ArpackNoConvergence):
        return False
    scale = SCREEN_RESIDUAL * float(np.linalg.norm(Psi))
    for theta, x in zip(vals, vecs.T, strict=True):
        if not abs(theta) >= 1.0 + SCREEN_GAP:
            continue
        res = float(np.linalg.norm(Psi @ x - theta * x) / np.linalg.norm(x))
        if res <= scale:
            return True
    return False


def smallest_stable_L(scenario: Scenario, eta: int, *,
                      L_max: int = DEFAULT_L_MAX) -> tuple[int, float] | None:
    """The smallest ``L`` in ``1..L_max`` with ``rho(Psi(L)) < 1`` and that radius (``None``:
    none up to ``L_max``). A one-member network has no rounds: its ``Psi`` is that of ``L``.

    Each ``L`` is decided by the dense eigenvalues of ``Psi(L)`` unless
    :func:`clearly_unstable` has shown it unstable first (large ``Psi`` only: at the
    100-sensor ring, 404 rows, that takes about a fifth of the dense problem's time).
    """
    if scenario.task(eta).network.size == 1:
        rho = psi_spectral_radius(scenario, eta)
        return (scenario.task(eta).network.L, rho) if is_stable(rho) else None
    for L in range(1, L_max + 1):
        Psi = _psi(scenario, eta, L)
        if clearly_unstable(Psi):
            continue
        rho = _radius(Psi)
        if is_stable(rho):
            return L, rho
    return None


def steady_h_c(scenario: Scenario, eta: int, L: int | None = None) -> tuple[float, bool]:
    """The steady tight bound on ``||D (x - r)||`` of task ``eta`` with ``L`` rounds (default:
    configured) and whether the coefficients converged within the horizon (only then is the
    value a bound for every later step; SPEC 5.2)."""
    net = scenario.task(eta).network
    tc = tight_coefficients(scenario, eta, network=net if L is None else with_rounds(net, L))
    return tc.bounds(10 ** 12, 0.0, 0.0).h_c, tc.converged


def trigger_can_fire(scenario: Scenario, eta: int, L: int | None = None) -> bool:
    """Whether task ``eta``'s certified trigger can fire with ``L`` rounds per step: ``Psi``
    stable and the steady tight ``h_c`` (converged) below the radius ``R``.

    This is Theorem 2's test (SPEC 5.5) in the limit: ``phi(m) = h_c(m) + ||D r(m+1) - c||``
    tends to the steady ``h_c`` because the reference ends at the centre, so ``h_c < R`` lets
    ``phi <= R`` hold for any dwell, from any finite initial bounds, given a long enough
    horizon (no chaining over the other tasks is needed).
    """
    if not is_stable(psi_spectral_radius(scenario, eta, L)):
        return False
    h_c, converged = steady_h_c(scenario, eta, L)
    return converged and h_c < scenario.task(eta).radius


@dataclass(frozen=True)
class LSearch:
    """Result of :func:`search_L` for one task (``None``: no such ``L`` in ``1..L_max``)."""

    L_max: int
    smallest_stable_L: int | None
    spectral_radius_at_stable_L: float | None
    smallest_firing_L: int | None


def search_L(scenario: Scenario, eta: int, *, L_max: int = DEFAULT_L_MAX) -> LSearch:
    """The smallest ``L`` at which task ``eta``'s ``Psi`` is stable, and the smallest at which,
    in addition, its trigger can fire (:func:`trigger_can_fire`), both in ``1..L_max``.

    The stability scan is cheap (one eigenvalue problem of size ``(N + 1) n`` per ``L``); each
    firing test computes the task's tight coefficients once, from the smallest stable ``L`` on.
    """
    found = smallest_stable_L(scenario, eta, L_max=L_max)
    if found is None:
        return LSearch(L_max, None, None, None)
    L_s, rho = found
    if scenario.task(eta).network.size == 1:
        return LSearch(L_max, L_s, rho, L_s if trigger_can_fire(scenario, eta) else None)
    firing = next((L for L in range(L_s, L_max + 1) if trigger_can_fire(scenario, eta, L)),
                  None)
    return LSearch(L_max, L_s, rho, firing)


def unstable_message(name: str, L: int, rho: float, found: tuple[int, float] | None,
                     L_max: int, *, searched: bool = True) -> str:
    """The one-line text of :class:`~dsn_core.errors.UnstableErrorSystemWarning`."""
    if not searched:
        fix = (f'the smallest stable L was not searched on loading (Psi has more than '
               f'{LOAD_SEARCH_MAX_DIM} rows; dsn-nav certify --search-L scans L = 1..{L_max})')
    elif found is not None:
        fix = f'the smallest stable L is {found[0]} (spectral radius {found[1]:.4g})'
    else:
        fix = f'no L up to {L_max} makes it stable'
    return (f'network {name}: the error system is unstable at L = {L} (spectral radius of Psi '
            f'{rho:.4g} >= 1): the estimates diverge and the trigger cannot fire; {fix}')


def warn_if_unstable(scenario: Scenario, *, L_max: int = DEFAULT_L_MAX,
                     stacklevel: int = 2) -> None:
    """Issue one :class:`~dsn_core.errors.UnstableErrorSystemWarning` per task network whose
    ``Psi`` is unstable at its configured ``L`` (naming it, ``rho`` and the smallest stable
    ``L``). A network's ``Psi`` does not depend on the task, so each is checked once."""
    seen: set[str] = set()
    for task in scenario.tasks:
        net = task.network
        if net.name in seen:
            continue
        seen.add(net.name)
        rho = psi_spectral_radius(scenario, task.index)
        if is_stable(rho):
            continue
        dim = (net.size + 1) * scenario.n
        searched = dim <= LOAD_SEARCH_MAX_DIM
        found = smallest_stable_L(scenario, task.index, L_max=L_max) if searched else None
        where = f'{scenario.source}: ' if scenario.source else ''
        msg = where + unstable_message(net.name, net.L, rho, found, L_max,
                                       searched=searched)
        warnings.warn(UnstableErrorSystemWarning(
            msg, network=net.name, L=net.L, spectral_radius=rho,
            smallest_stable_L=None if found is None else found[0],
            L_max=L_max if searched else 0),
            stacklevel=stacklevel + 1)
