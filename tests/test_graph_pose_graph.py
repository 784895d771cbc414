"""The sparse SE(2) pose graph: kernel against references, solver on known problems."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from slamcore.geometry import between, compose, wrap_angles
from slamcore.graph._kernels import edge_normal_blocks
from slamcore.graph.pose_graph import PoseGraph, _assemble, robust_cost, robust_weights

INFO = np.diag([1 / 0.02**2, 1 / 0.02**2, 1 / 0.005**2])


def _reference_error(xi, xj, z):
    """e_ij from the geometry helpers: between(x_i, x_j) seen from z, angle wrapped."""
    rel = between(xi, xj)
    c, s = np.cos(z[2]), np.sin(z[2])
    d = rel[:2] - z[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap_angles(rel[2] - z[2])])


def _numeric_jacobian(xi, xj, z, wrt):
    step = 1e-6
    jac = np.zeros((3, 3))
    for k in range(3):
        delta = np.zeros(3)
        delta[k] = step
        if wrt == "i":
            plus, minus = _reference_error(xi + delta, xj, z), _reference_error(xi - delta, xj, z)
        else:
            plus, minus = _reference_error(xi, xj + delta, z), _reference_error(xi, xj - delta, z)
        jac[:, k] = wrap_angles(plus - minus) / (2 * step)
    return jac


def test_edge_kernel_matches_numeric_jacobians_and_block_products():
    rng = np.random.default_rng(0)
    poses = rng.uniform([-5, -5, -np.pi], [5, 5, np.pi], size=(6, 3))
    edge_from = np.array([0, 1, 2, 5, 3], dtype=np.int64)
    edge_to = np.array([1, 2, 4, 0, 3 + 1], dtype=np.int64)
    measurements = rng.uniform([-2, -2, -3], [2, 2, 3], size=(5, 3))
    information = np.stack([INFO * (k + 1) for k in range(5)])
    weights = rng.uniform(0.1, 1.0, size=5)
    errors, chi2, hessian, gradient = edge_normal_blocks(
        poses, edge_from, edge_to, measurements, information, weights
    )
    for k in range(5):
        xi, xj, z = poses[edge_from[k]], poses[edge_to[k]], measurements[k]
        e = _reference_error(xi, xj, z)
        np.testing.assert_allclose(errors[k], e, atol=1e-12)
        assert chi2[k] == pytest.approx(e @ information[k] @ e, rel=1e-10)
        a, b = _numeric_jacobian(xi, xj, z, "i"), _numeric_jacobian(xi, xj, z, "j")
        w = weights[k] * information[k]
        expected = [a.T @ w @ a, a.T @ w @ b, b.T @ w @ a, b.T @ w @ b]
        for block, reference in zip(hessian[k], expected, strict=True):
            np.testing.assert_allclose(block, reference, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(gradient[k, 0], a.T @ w @ e, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(gradient[k, 1], b.T @ w @ e, rtol=1e-5, atol=1e-3)


def test_sparse_assembly_matches_dense_loop_reference_with_a_fixed_node():
    rng = np.random.default_rng(1)
    n_nodes, n_edges = 5, 7
    edge_from = np.array([0, 1, 2, 3, 0, 1, 4], dtype=np.int64)
    edge_to = np.array([1, 2, 3, 4, 4, 3, 0], dtype=np.int64)
    hessian_blocks = rng.normal(size=(n_edges, 4, 3, 3))
    gradient_blocks = rng.normal(size=(n_edges, 2, 3))
    variable = np.array([-1, 0, 1, 2, 3], dtype=np.int64)  # node 0 fixed
    hessian, gradient = _assemble(hessian_blocks, gradient_blocks, edge_from, edge_to, variable, 12)
    assert sp.issparse(hessian)
    dense = np.zeros((3 * n_nodes, 3 * n_nodes))
    rhs = np.zeros(3 * n_nodes)
    for k in range(n_edges):
        i, j = edge_from[k], edge_to[k]
        for block, (r, c) in zip(hessian_blocks[k], [(i, i), (i, j), (j, i), (j, j)], strict=True):
            dense[3 * r : 3 * r + 3, 3 * c : 3 * c + 3] += block
        rhs[3 * i : 3 * i + 3] += gradient_blocks[k, 0]
        rhs[3 * j : 3 * j + 3] += gradient_blocks[k, 1]
    np.testing.assert_allclose(hessian.toarray(), dense[3:, 3:], atol=1e-12)
    np.testing.assert_allclose(gradient, rhs[3:], atol=1e-12)


def test_two_parallel_edges_give_the_information_weighted_mean():
    # hand-computed: z = 1 m with information w, z = 2 m with 3w -> x1 = (1 + 3 * 2) / 4
    graph = PoseGraph()
    graph.add_node([0.0, 0.0, 0.0])
    graph.add_node([0.5, 0.3, 0.1])
    graph.add_edge(0, 1, [1.0, 0.0, 0.0], np.eye(3))
    graph.add_edge(0, 1, [2.0, 0.0, 0.0], 3.0 * np.eye(3))
    result = graph.optimize(robust=None)
    np.testing.assert_allclose(result.poses[1], [1.75, 0.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(result.poses[0], [0.0, 0.0, 0.0])
    # chi2 at the optimum: 1 * 0.75^2 + 3 * 0.25^2
    assert result.final_chi2 == pytest.approx(0.75, rel=1e-6)
    assert result.converged


def test_a_chain_is_exact_and_the_fixed_node_stays():
    graph = PoseGraph()
    for k in range(4):
        graph.add_node([k * 0.9, 0.1 * k, 0.0])
    step = np.array([1.0, 0.0, np.pi / 2])
    for k in range(3):
        graph.add_edge(k, k + 1, step, INFO)
    result = graph.optimize(robust=None, fixed=[0])
    expected = [np.zeros(3)]
    for _ in range(3):
        expected.append(compose(expected[-1], step))
    np.testing.assert_allclose(result.poses, np.array(expected), atol=1e-9)
    assert result.final_chi2 < 1e-12


def _loop_problem(wrong_closure: bool):
    """A 200-node circle with biased odometry, ten correct closures and maybe a wrong one."""
    rng = np.random.default_rng(2)
    n = 200
    angles = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    radius = 10.0
    true = np.column_stack(
        (radius * np.cos(angles), radius * np.sin(angles), wrap_angles(angles + np.pi / 2))
    )
    steps = between(true[:-1], true[1:])
    odometry = steps * np.array([1.02, 1.0, 1.0]) + np.array([0.0, 0.0, 0.004])
    odometry += rng.normal(0.0, [0.002, 0.002, 0.0005], size=steps.shape)
    graph = PoseGraph()
    pose = true[0]
    graph.add_node(pose)
    for k in range(n - 1):
        pose = compose(pose, odometry[k])
        graph.add_node(pose)
        graph.add_edge(k, k + 1, odometry[k], INFO)
    for k in range(0, 20, 2):
        j = n - 20 + k
        graph.add_edge(k, j, between(true[k], true[j]), INFO, robust=True)
    if wrong_closure:
        graph.add_edge(50, n - 3, between(true[150], true[n - 3]), INFO, robust=True)
    return graph, true


def test_drifted_loop_with_correct_closures_shrinks_the_error():
    graph, true = _loop_problem(wrong_closure=False)
    before = np.hypot(*(graph.poses()[:, :2] - true[:, :2]).T)
    result = graph.optimize(robust=None)
    after = np.hypot(*(result.poses[:, :2] - true[:, :2]).T)
    assert before.max() > 5.0
    assert after.max() < 0.1 * before.max()
    for k in range(0, 20, 2):  # the closures themselves are met to a few millimetres
        residual = between(result.poses[k], result.poses[180 + k])
        np.testing.assert_allclose(residual, between(true[k], true[180 + k]), atol=5e-3)
    assert result.final_chi2 < 1e-3 * result.initial_chi2


def test_a_slip_on_a_weak_odometry_edge_is_undone_by_a_closure():
    # a square driven exactly except one 0.8 m slip whose edge says it is uncertain
    steps = [np.array([1.0, 0.0, 0.0])] * 9 + [np.array([1.0, 0.0, np.pi / 2])]
    steps = steps * 4
    true = [np.zeros(3)]
    for step in steps:
        true.append(compose(true[-1], step))
    true = np.array(true)
    graph = PoseGraph()
    graph.add_node(true[0])
    pose = true[0]
    for k, step in enumerate(steps):
        measured = step + (np.array([0.8, 0.0, 0.0]) if k == 13 else 0.0)
        pose = compose(pose, measured)
        graph.add_node(pose)
        graph.add_edge(k, k + 1, measured, INFO * (1e-6 if k == 13 else 1.0))
    graph.add_edge(0, len(steps), between(true[0], true[-1]), INFO, robust=True)
    before = np.hypot(*(graph.poses()[:, :2] - true[:, :2]).T).max()
    result = graph.optimize(robust="dcs")
    after = np.hypot(*(result.poses[:, :2] - true[:, :2]).T).max()
    assert before > 0.7
    assert after < 0.01


@pytest.mark.parametrize("kernel, parameter, tolerance", [("dcs", 1.0, 1.1), ("huber", 1.0, 2.0)])
def test_robust_kernel_down_weights_a_wrong_closure(kernel, parameter, tolerance):
    clean_graph, true = _loop_problem(wrong_closure=False)
    clean = clean_graph.optimize(robust=None)
    clean_error = np.hypot(*(clean.poses[:, :2] - true[:, :2]).T).max()
    graph, _ = _loop_problem(wrong_closure=True)
    result = graph.optimize(robust=kernel, robust_parameter=parameter)
    plain = graph.optimize(robust=None)
    error = np.hypot(*(result.poses[:, :2] - true[:, :2]).T).max()
    plain_error = np.hypot(*(plain.poses[:, :2] - true[:, :2]).T).max()
    robust_edges = graph.edges()[4]
    weights = result.edge_weights[robust_edges]
    assert weights[-1] < 0.01  # the wrong closure
    assert np.all(weights[:-1] > 0.5)  # the ten right ones
    assert np.all(result.edge_weights[~robust_edges] == 1.0)  # odometry stays plain
    assert error < tolerance * clean_error + 0.01
    assert plain_error > 10.0 * clean_error


def test_huber_and_dcs_weights_follow_their_formulas():
    chi2 = np.array([0.0, 0.5, 1.0, 4.0, 100.0])
    np.testing.assert_allclose(robust_weights(chi2, "huber", 1.0), [1, 1, 1, 0.5, 0.1])
    phi = 1.0
    scale = np.minimum(1.0, 2 * phi / (phi + chi2))
    np.testing.assert_allclose(robust_weights(chi2, "dcs", phi), scale**2)
    np.testing.assert_allclose(robust_weights(chi2, None, phi), 1.0)
    # both costs are continuous at their thresholds and equal chi2 inside
    assert robust_cost(np.array([1.0]), "huber", 1.0)[0] == pytest.approx(1.0)
    assert robust_cost(np.array([1.0]), "dcs", 1.0)[0] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        robust_weights(chi2, "cauchy", 1.0)


def test_graph_edge_cases():
    graph = PoseGraph()
    with pytest.raises(ValueError):
        graph.optimize()
    graph.add_node([1.0, 2.0, 0.5])
    result = graph.optimize()  # one node, no edges: nothing to do
    np.testing.assert_allclose(result.poses, [[1.0, 2.0, 0.5]])
    assert result.iterations == 0
    with pytest.raises(ValueError):
        graph.add_edge(0, 0, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError):
        graph.add_node([np.nan, 0.0, 0.0])
    graph.add_node([2.0, 2.0, 0.5])
    with pytest.raises(ValueError):
        graph.add_edge(0, 1, np.zeros(3), np.array([[1.0, 2.0, 0], [0, 1, 0], [0, 0, 1]]))
    copy = graph.copy()
    copy.add_node([0.0, 0.0, 0.0])
    assert graph.n_nodes == 2 and copy.n_nodes == 3
