"""Gain design, graph quantities and references: properties, not magic numbers."""

from __future__ import annotations

import numpy as np
import pytest

from dsn_core import design
from dsn_core.bounds import paper_controller_parameters, paper_task_parameters
from dsn_core.errors import DesignError
from dsn_core.reference import dynamics_residual, equilibrium_residual
from dsn_core.scenario import load_scenario

from helpers import MIXED, PAPER


@pytest.fixture(scope='module', params=[PAPER, MIXED], ids=['paper', 'mixed'])
def scenario(request):
    return load_scenario(request.param)


def test_controller_poles_are_achieved(scenario):
    got = np.sort(np.linalg.eigvals(scenario.A + scenario.B @ scenario.K).real)
    want = np.sort(scenario.controller_poles_requested)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_observer_poles_are_achieved_with_the_stacked_gains(scenario):
    for net in scenario.networks.values():
        C = np.vstack([scenario.sensors[i].C for i in net.members])
        G = design.stack_observer_gain([net.gains[i] for i in net.members])
        got = np.sort(np.linalg.eigvals(scenario.A - G @ C).real)
        np.testing.assert_allclose(got, np.sort(net.observer_poles_requested), atol=1e-8)


def test_gain_split_and_stack_are_inverse():
    rng = np.random.default_rng(0)
    G = rng.normal(size=(4, 5))
    parts = design.split_observer_gain(G, [1, 2, 2])
    assert [p.shape for p in parts] == [(4, 1), (4, 2), (4, 2)]
    np.testing.assert_allclose(design.stack_observer_gain(parts), G)


def test_dependent_rows_use_a_row_basis_and_minimum_norm_gain():
    sc = load_scenario(PAPER)
    net = sc.task(1).network
    C = np.vstack([sc.sensors[i].C for i in net.members])    # rank 2, four rows
    C_r, M = design.row_basis(C)
    assert C_r.shape[0] == np.linalg.matrix_rank(C) == 2
    np.testing.assert_allclose(M @ C_r, C, atol=1e-12)
    G = design.stack_observer_gain([net.gains[i] for i in net.members])
    # Minimum norm: G lies in the row space of M^T (no component in null(M^T)).
    null = np.linalg.svd(M.T)[2][2:]
    np.testing.assert_allclose(G @ null.T, 0, atol=1e-9)


def test_lyapunov_residual_is_zero(scenario):
    for F in [scenario.A + scenario.B @ scenario.K] + [
            scenario.A - design.stack_observer_gain([n.gains[i] for i in n.members])
            @ np.vstack([scenario.sensors[i].C for i in n.members])
            for n in scenario.networks.values()]:
        P = design.lyapunov_identity(F)
        res = F.T @ P @ F + np.eye(F.shape[0]) - P
        assert np.max(np.abs(res)) <= 1e-9 * np.max(np.abs(P))
        assert np.min(np.linalg.eigvalsh(P)) >= 1.0 - 1e-9


def test_alpha_in_range_and_consensus_contracts(scenario):
    for net in scenario.networks.values():
        assert 0 < net.alpha < 2 / net.spectrum.lambda_max
        assert net.lambda_c < 1
        W = np.eye(net.size) - net.alpha * net.laplacian
        # W preserves the average and contracts disagreement at rate lambda_c.
        np.testing.assert_allclose(W.sum(axis=1), 1.0)
        ev = np.sort(np.abs(np.linalg.eigvals(W)))
        assert ev[-2] == pytest.approx(net.lambda_c)


def test_references_satisfy_the_dynamics_and_end_at_rest(scenario):
    prev = scenario.start_position
    for task in scenario.tasks:
        ref = task.reference
        assert dynamics_residual(scenario.A, scenario.B, ref) < 1e-12
        assert equilibrium_residual(scenario.A, scenario.B, ref) < 1e-12
        np.testing.assert_allclose(task.D @ ref.r[0], prev, atol=1e-9)
        np.testing.assert_allclose(task.D @ ref.r[-1], task.center, atol=1e-9)
        r_end, u_end = ref.at(ref.length + 10)
        np.testing.assert_array_equal(r_end, ref.r[-1])
        np.testing.assert_array_equal(u_end, 0)
        prev = task.center


def test_seed_reference_lengths_and_start_state():
    sc = load_scenario(PAPER)
    assert [t.reference.length for t in sc.tasks] == [501, 301, 601]
    np.testing.assert_array_equal(sc.task(1).reference.r[0], [100, 0, 20, 0])
    assert sc.q_r == pytest.approx(np.linalg.norm([0, -0.1, 0, -0.06]))


def test_undetectable_network_is_refused():
    A = np.array([[1.0, 0.01], [0, 1.0]])
    C = np.array([[0.0, 1.0]])        # velocity only: position unobservable, eigenvalue 1
    assert not design.is_detectable(A, C)
    with pytest.raises(DesignError, match='detectable'):
        design.place_observer(A, C, [0.1, 0.2], field='x')


def test_theorem1_recipe_on_the_seed_scenario():
    sc = load_scenario(PAPER)
    ctrl = paper_controller_parameters(sc)
    for eta in (1, 2, 3):
        pp = paper_task_parameters(sc, eta, ctrl)
        # rho = tau sits on the boundary of the first condition of (eq_rho_gamma).
        lhs = (1 + pp.rho) * (1 + pp.tau)
        assert lhs == pytest.approx((pp.lam_max_P - 2 / 3) / (pp.lam_max_P - 1), rel=1e-12)
        assert pp.gamma >= np.sqrt(2)
        assert pp.required_L == int(np.ceil(max(pp.d, pp.e)))
        assert 19 <= pp.required_L <= 23          # the paper's L = 5 is far too small
        assert not pp.L_sufficient
        assert not pp.condition_holds            # Theorem 2's condition fails by ~1e18
