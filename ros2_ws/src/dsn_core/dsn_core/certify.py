"""Offline certification of a scenario (what ``dsn-nav certify`` prints).

Per task: the achieved poles, collective detectability, ``alpha`` and ``lambda_c``, Theorem 1's
required ``L`` against the configured ``L``, the steady-state ``paper`` and ``tight`` bounds,
and Theorem 2's condition and running-time bound per bound mode (SPEC 5.1, 5.2, 5.5), and the
stability of the tight error system ``Psi`` (SPEC 5.2): its spectral radius at the configured
``L``, whether the trigger can fire, and, when it cannot (or when asked), the smallest ``L`` in
``1..L_max`` at which ``Psi`` is stable and the smallest at which the trigger can fire
(:mod:`dsn_core.stability`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dsn_core import design
from dsn_core.bounds import (
    paper_controller_parameters,
    paper_task_parameters,
    running_time_bounds,
    tight_coefficients,
)
from dsn_core.scenario import Scenario, Task
from dsn_core.stability import DEFAULT_L_MAX, is_stable, search_L


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _poles(p: np.ndarray[Any, Any]) -> list[Any]:
    out: list[Any] = []
    for z in sorted(np.asarray(p, dtype=complex), key=lambda z: (z.real, z.imag)):
        out.append(float(z.real) if abs(z.imag) < 1e-12 else [float(z.real), float(z.imag)])
    return out


def _error_system_report(sc: Scenario, task: Task, rho: float, h_c: float, converged: bool, *,
                         search: bool | None, L_max: int) -> dict[str, Any]:
    """``error_system`` of a task's certify entry: ``rho(Psi)`` at the configured ``L``, whether
    the trigger can fire (``Psi`` stable and the converged steady tight ``h_c < R``), and the
    search over ``L`` (run when ``search`` is true, or when it is ``None`` and ``Psi`` is
    unstable; ``None`` when not run)."""
    stable = is_stable(rho)
    fires = stable and converged and h_c < task.radius
    out: dict[str, Any] = {'spectral_radius': rho, 'stable': stable, 'trigger_can_fire': fires,
                           'L_search': None}
    if search or (search is None and not stable):
        found = search_L(sc, task.index, L_max=L_max)
        out['L_search'] = {'L_max': found.L_max,
                           'smallest_stable_L': found.smallest_stable_L,
                           'spectral_radius_at_smallest_stable_L':
                               found.spectral_radius_at_stable_L,
                           'smallest_firing_L': found.smallest_firing_L}
    return out


def certify(scenario: Scenario, *, search_L: bool | None = None,
            L_max: int = DEFAULT_L_MAX) -> dict[str, Any]:
    """Certification report of ``scenario`` as a JSON-able dictionary.

    ``search_L``: search ``L = 1..L_max`` for the smallest stable ``L`` and the smallest at
    which the trigger can fire, for every task (``True``), for none (``False``) or only for
    the tasks whose error system is unstable at the configured ``L`` (``None``, the default).
    The search costs one eigenvalue problem per ``L`` up to the smallest stable one, then the
    tight coefficients once per ``L`` until the trigger can fire: seconds on the seed when it
    never can (a radius below the steady bound), which is why a stable but infeasible task is
    only searched when asked.
    """
    sc = scenario
    ctrl = paper_controller_parameters(sc)
    # The tight coefficients are the costly part at scale: computed once per task, for the
    # steady bounds below and for Theorem 2's chain; an unstable task's only as far as they
    # can decide (stop_above: from there on no bound comes down to its radius).
    coefs = [tight_coefficients(sc, task.index, stop_above=task.radius) for task in sc.tasks]
    rt = {'tight': running_time_bounds(sc, 'tight', coefficients=coefs),
          'paper': running_time_bounds(sc, 'paper')}
    tasks: list[dict[str, Any]] = []
    for task in sc.tasks:
        eta = task.index
        net = task.network
        C_stack = np.vstack([sc.sensors[i].C for i in net.members])
        pp = paper_task_parameters(sc, eta, ctrl)
        tc = coefs[eta - 1]
        steady = tc.bounds(10 ** 12, 0.0, 0.0)
        # Paper steady state: hbar_e -> sqrt(b_tilde), hbar_c -> sqrt(beta/lmin* S_inf),
        # S_inf = (||BK|| sqrt(b_tilde) + q_w)^2 / (1 - lambda).
        he_inf = math.sqrt(pp.b_tilde)
        hc_inf = math.sqrt(ctrl.beta / ctrl.lam_min
                           * (ctrl.BK_norm * he_inf + sc.q_w) ** 2 / (1.0 - ctrl.lam))
        tasks.append({
            'task': eta,
            'network': net.name,
            'members': list(net.members),
            'reporting': net.reporting,
            'observer_poles_requested': (list(net.observer_poles_requested)
                                         if net.observer_poles_requested else None),
            'observer_poles_achieved': _poles(net.observer_poles_achieved),
            'collectively_detectable': design.is_detectable(sc.A, C_stack),
            'alpha': net.alpha,
            'alpha_max': 2.0 / net.spectrum.lambda_max if net.size > 1 else None,
            'lambda_2': net.spectrum.lambda_2,
            'lambda_max': net.spectrum.lambda_max,
            'lambda_c': net.lambda_c,
            'configured_L': net.L,
            'required_L': pp.required_L,
            'L_sufficient': pp.L_sufficient,
            'theorem1': {'rho': pp.rho, 'tau': pp.tau, 'gamma': pp.gamma, 'd': pp.d,
                         'e': pp.e, 'lambda_max_P': pp.lam_max_P,
                         'lambda_min_P': pp.lam_min_P, 'q_eta': pp.q_eta},
            'tight_h_e_steady': _num(steady.h_e),
            'tight_h_c_steady': _num(steady.h_c),
            'tight_hbar_e_steady': _num(steady.hbar_e),
            'tight_hbar_c_steady': _num(steady.hbar_c),
            'tight_error_system_spectral_radius': tc.spectral_radius,
            'error_system': _error_system_report(sc, task, tc.spectral_radius, steady.h_c,
                                                 tc.converged, search=search_L, L_max=L_max),
            'paper_h_e_steady': _num(pp.D_norm * he_inf),
            'paper_h_c_steady': _num(pp.D_norm * hc_inf),
            'radius': task.radius,
            'dwell': task.dwell,
            'theorem2_condition': {'rhs': _num(pp.condition_rhs),
                                   'holds': pp.condition_holds},
            'running_time_bound': {
                'tight': rt['tight'][eta - 1].delta_t,
                'paper': rt['paper'][eta - 1].delta_t,
                'oracle': None,
            },
        })
    def _total(mode: str) -> int | None:
        vals = [r.delta_t for r in rt[mode]]
        return None if any(v is None for v in vals) else int(sum(v for v in vals if v))

    return {
        'scenario': sc.name,
        'scenario_file': sc.source,
        'controller_poles_requested': (list(sc.controller_poles_requested)
                                       if sc.controller_poles_requested else None),
        'controller_poles_achieved': _poles(sc.controller_poles_achieved),
        'q_w': sc.q_w, 'q_v': sc.q_v, 'q_x': sc.q_x, 'q_r': sc.q_r,
        'horizon': sc.horizon,
        'dwell_mode': sc.dwell_mode,
        'paper_controller': {'lambda_max_P_star': ctrl.lam_max,
                             'lambda_min_P_star': ctrl.lam_min, 'lambda': ctrl.lam,
                             'beta': ctrl.beta},
        'tasks': tasks,
        'mission_steps_bound': {'tight': _total('tight'), 'paper': _total('paper'),
                                'oracle': None},
        'notes': [
            "running_time_bound is Theorem 2's delta_t per task (steps from the task start, "
            'worst-case initial bounds chained over tasks); null = infeasible within the '
            'horizon.',
            'oracle has no certified bound (it reads the true state: simulation only).',
            'error_system: spectral radius of the tight error system Psi at the configured L '
            '(stable: < 1); the trigger can fire when Psi is stable and the steady tight h_c '
            'is below the radius; L_search (run when Psi is unstable or when asked with '
            '--search-L, else null) scans L = 1..L_max in order for the smallest stable L and '
            'the smallest L at which the trigger can fire (null = none up to L_max).',
        ],
    }


def _format_error_system(L: int, es: dict[str, Any]) -> str:
    """The ``error system`` line(s) of a task in :func:`format_certify`."""
    line = (f"  error system Psi at L = {L}: spectral radius {es['spectral_radius']:.4g} -> "
            + ('stable' if es['stable'] else 'UNSTABLE (the estimates diverge)')
            + ('; the trigger can fire' if es['trigger_can_fire'] else
               '; the trigger cannot fire'))
    srch = es['L_search']
    if srch is None:
        return line + ('' if es['trigger_can_fire'] else
                       ' (--search-L searches for an L at which it can)')
    top = srch['L_max']
    stable = srch['smallest_stable_L']
    firing = srch['smallest_firing_L']
    stable_txt = (f"{stable} (spectral radius {srch['spectral_radius_at_smallest_stable_L']:.4g})"
                  if stable is not None else f'none up to L_max = {top}')
    firing_txt = str(firing) if firing is not None else f'none up to L_max = {top}'
    return (f'{line}\n  search L = 1..{top}: smallest stable L = {stable_txt}; smallest L at '
            f'which the trigger can fire = {firing_txt}')


def format_certify(rep: dict[str, Any]) -> str:
    """Human-readable rendering of :func:`certify`."""
    def f(x: Any) -> str:
        if x is None:
            return 'infeasible'
        if isinstance(x, float):
            return f'{x:.4g}'
        return str(x)

    lines = [f"scenario {rep['scenario']} ({rep['scenario_file']})",
             f"  controller poles achieved: {rep['controller_poles_achieved']}",
             f"  q_w={f(rep['q_w'])} q_v={f(rep['q_v'])} q_x={f(rep['q_x'])} "
             f"q_r={f(rep['q_r'])}  horizon={rep['horizon']}  dwell={rep['dwell_mode']}"]
    for t in rep['tasks']:
        lines += [
            f"task {t['task']}: network {t['network']} {t['members']} reporting "
            f"{t['reporting']}, target radius {f(t['radius'])}, dwell {t['dwell']}",
            f"  observer poles achieved {[round(p, 6) if isinstance(p, float) else p for p in t['observer_poles_achieved']]}"  # noqa: E501
            f"; collectively detectable: {t['collectively_detectable']}",
            f"  alpha={f(t['alpha'])} (max {f(t['alpha_max'])})  lambda_2={f(t['lambda_2'])} "
            f"lambda_max={f(t['lambda_max'])}  lambda_c={f(t['lambda_c'])}",
            f"  Theorem 1: required L = {t['required_L']}, configured L = {t['configured_L']}"
            f" -> {'sufficient' if t['L_sufficient'] else 'NOT sufficient'}",
            f"  steady bounds  tight: h_e={f(t['tight_h_e_steady'])} "
            f"h_c={f(t['tight_h_c_steady'])} (full state: {f(t['tight_hbar_e_steady'])}, "
            f"{f(t['tight_hbar_c_steady'])})   paper: h_e={f(t['paper_h_e_steady'])} "
            f"h_c={f(t['paper_h_c_steady'])}",
            f"  Theorem 2 condition (paper): R > {f(t['theorem2_condition']['rhs'])} -> "
            f"{'holds' if t['theorem2_condition']['holds'] else 'fails'}",
            f"  running-time bound (steps): tight {f(t['running_time_bound']['tight'])}, "
            f"paper {f(t['running_time_bound']['paper'])}, oracle n/a (simulation only)",
            _format_error_system(t['configured_L'], t['error_system']),
        ]
    mb = rep['mission_steps_bound']
    lines.append(f"mission steps bound: tight {f(mb['tight'])}, paper {f(mb['paper'])}")
    return '\n'.join(lines)
