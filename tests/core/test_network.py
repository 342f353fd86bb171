"""The delayed digraph: Laplacian, Lemma 1's left eigenvector, Theorem 1's prediction, builders
and validation (paper Sec. II-A)."""

import pickle

import numpy as np
import pytest
from graph_reference import roots_by_search
from numpy.testing import assert_allclose

from consensus_env import PAPER_EDGES, Network


def left_null_vector(L: np.ndarray) -> np.ndarray:
    """gamma with gamma^T L = 0 and sum(gamma) = 1, from the SVD of L^T (independent of the
    package's least-squares solve)."""
    _, s, Vt = np.linalg.svd(L.T)
    g = Vt[-1]
    return g / g.sum()


def builders():
    yield "ring5", Network.ring(5)
    yield "ring2", Network.ring(2, weight=1.3, delay=0.1)
    yield "chain4", Network.chain(4)
    yield "chain1", Network.chain(1)
    yield "star6", Network.star(6)
    yield "star5_hub3", Network.star(5, hub=3)
    yield "complete4", Network.complete(4, weight=0.7, delay=0.05)
    yield "from_edges", Network.from_edges(4, [(1, 0), (2, 1, 2.0), (0, 2, 0.3, 0.25), (3, 2)])
    yield "paper", Network.paper()
    for seed in range(8):
        for n in (2, 3, 5, 7):
            yield f"random_n{n}_s{seed}", Network.random(n, seed)
    yield "random_dense", Network.random(6, 42, p=0.9)
    yield "random_tree", Network.random(6, 43, p=0.0)


ALL = list(builders())


@pytest.mark.parametrize("name, net", ALL, ids=[a for a, _ in ALL])
def test_laplacian_and_lemma1(name, net):
    W, L, g = net.weights, net.laplacian, net.gamma
    n = net.n
    assert L.shape == (n, n)
    assert_allclose(L, np.diag(W.sum(axis=1)) - W, atol=0)
    assert_allclose(L.sum(axis=1), 0.0, atol=1e-12)  # L 1 = 0
    assert_allclose(g @ L, 0.0, atol=1e-10)  # gamma^T L = 0
    assert np.all(g >= 0)
    assert g.sum() == pytest.approx(1.0, abs=1e-12)
    roots = roots_by_search(W)
    assert roots, "every builder must give a graph with a directed spanning tree"
    assert set(np.flatnonzero(g > 1e-9).tolist()) == roots  # Lemma 1 item 3
    assert set(net.roots.tolist()) == roots
    assert_allclose(g, left_null_vector(L), atol=1e-9)
    # Lemma 1 item 1: a simple zero eigenvalue, the rest in the open right half plane
    ev = np.sort_complex(np.linalg.eigvals(L))
    assert abs(ev[0]) < 1e-9
    assert np.all(ev[1:].real > 1e-9)


def test_paper_graph_gamma_closed_form():
    """Column j of gamma^T L = 0 reads gamma_j d_j = sum_i gamma_i w_ij; for the paper graph
    (w = 0.5) this gives g2 = g3 = g4 = g5, g6 = 2 g5, g1 = 2 g6 = 4 g5, hence g5 = 1/10."""
    net = Network.paper()
    W = np.zeros((6, 6))
    for i, j in PAPER_EDGES:
        W[i - 1, j - 1] = 0.5
    assert_allclose(net.weights, W)
    L = np.diag(W.sum(1)) - W
    A = np.vstack([L.T, np.ones(6)])
    b = np.r_[np.zeros(6), 1.0]
    by_hand = np.linalg.solve(A.T @ A, A.T @ b)
    expected = np.array([0.4, 0.1, 0.1, 0.1, 0.1, 0.2])
    assert_allclose(by_hand, expected, atol=1e-12)
    assert_allclose(net.gamma, expected, atol=1e-12)
    assert_allclose(net.delays[W > 0], 0.5)
    assert np.all(net.delays[W == 0] == 0)
    assert np.all(net.delay_steps[W > 0] == 100)


def predicted_by_hand(net, xo0):
    s = 0.0
    for k in range(net.n):
        for l in range(net.n):
            s += net.gamma[k] * net.weights[k, l] * net.delays[k, l]
    return sum(net.gamma[k] * xo0[k] for k in range(net.n)) / (1.0 + s)


@pytest.mark.parametrize("name, net", ALL[:12] + ALL[-6:], ids=[a for a, _ in ALL[:12] + ALL[-6:]])
def test_predicted_consensus_closed_form(name, net):
    xo0 = np.random.default_rng(net.n).normal(size=(net.n, 2))
    assert_allclose(net.predicted_consensus(xo0), predicted_by_hand(net, xo0), rtol=1e-12, atol=1e-12)


def test_predicted_consensus_paper_numbers():
    """sum_k gamma_k sum_l w_kl T_kl = T sum_k gamma_k d_k
    = 0.5 (0.4*0.5 + 3*0.1*0.5 + 0.1*1.0 + 0.2*1.0) = 0.325."""
    net = Network.paper()
    assert net.delay_scale == pytest.approx(1.0 / 1.325, rel=1e-12)
    xo0 = np.ones((6, 2))
    assert_allclose(net.predicted_consensus(xo0), np.full(2, 1.0 / 1.325), rtol=1e-12)
    # without delays the prediction is the gamma-weighted average itself
    W = net.weights
    assert_allclose(
        Network(W, 0.0).predicted_consensus(np.arange(12.0).reshape(6, 2)),
        net.gamma @ np.arange(12.0).reshape(6, 2),
        rtol=1e-12,
    )
    with pytest.raises(ValueError, match="xo0"):
        net.predicted_consensus(np.zeros((5, 2)))


def test_builders_structure():
    assert Network.ring(4).edges == [(0, 3), (1, 0), (2, 1), (3, 2)]
    assert Network.chain(3).edges == [(1, 0), (2, 1)]
    assert Network.star(4, hub=2).edges == [(0, 2), (1, 2), (3, 2)]
    assert len(Network.complete(5).edges) == 20
    net = Network.from_edges(3, [(1, 0), (2, 1, 2.0), (0, 2, 0.3, 0.25)], weight=0.5, delay=0.5)
    assert_allclose(net.weights, [[0, 0, 0.3], [0.5, 0, 0], [0, 2.0, 0]])
    assert_allclose(net.delays, [[0, 0, 0.25], [0.5, 0, 0], [0, 0.5, 0]])
    # gamma of a chain is concentrated on its root, of a star on its hub, uniform on a ring
    assert_allclose(Network.chain(4).gamma, [1, 0, 0, 0], atol=1e-12)
    assert_allclose(Network.star(4, hub=1).gamma, [0, 1, 0, 0], atol=1e-12)
    assert_allclose(Network.ring(5).gamma, np.full(5, 0.2), atol=1e-12)
    assert_allclose(Network.complete(4).gamma, np.full(4, 0.25), atol=1e-12)


def test_delay_rounding_and_steps():
    net = Network.ring(3, delay=0.1 + 0.2)  # 0.30000000000000004: a whole number within 1e-9
    assert np.all(net.delay_steps[net.weights > 0] == 60)
    assert_allclose(net.delays[net.weights > 0], 0.3, atol=1e-15)
    net = Network.ring(3, delay=0.5, dt=0.01)
    assert np.all(net.delay_steps[net.weights > 0] == 50)
    # delays on non-edges are ignored
    T = np.full((3, 3), 0.0123)
    T[Network.ring(3).weights > 0] = 0.02
    assert np.all(Network(Network.ring(3).weights, T).delays[Network.ring(3).weights == 0] == 0)


@pytest.mark.parametrize("seed", range(20))
def test_random_is_seeded_and_spanning(seed):
    n = 2 + seed % 6
    a = Network.random(n, seed)
    b = Network.random(n, seed)
    assert a == b and hash(a) == hash(b)
    assert np.array_equal(a.weights, b.weights) and np.array_equal(a.delays, b.delays)
    assert roots_by_search(a.weights)
    lo, hi = 0.2, 1.0
    w = a.weights[a.weights > 0]
    assert np.all((w >= lo) & (w <= hi))
    assert np.all(a.delay_steps <= 100)
    sparse = Network.random(n, seed, p=0.0)
    assert len(sparse.edges) == n - 1  # just the spanning tree
    assert roots_by_search(sparse.weights)


def test_random_differs_between_seeds():
    nets = {Network.random(6, s) for s in range(10)}
    assert len(nets) > 5


def test_random_delay_range():
    net = Network.random(5, 3, delay_steps_range=(4, 6), dt=0.005)
    d = net.delay_steps[net.weights > 0]
    assert np.all((d >= 4) & (d <= 6))


def test_equality_and_pickle():
    a = Network.paper()
    assert a == Network.paper()
    assert a != Network.ring(6)
    assert pickle.loads(pickle.dumps(a)) == a
    assert a != Network.paper(dt=0.01)


def test_arrays_read_only():
    net = Network.paper()
    for arr in (net.weights, net.delays, net.delay_steps, net.gamma):
        with pytest.raises(ValueError):
            arr[0, ...] = 1.0


RING = Network.ring(3).weights


@pytest.mark.parametrize(
    "weights, delays, kwargs, match",
    [
        (np.zeros((2, 3)), 0.0, {}, "weights must be a non-empty square"),
        (np.zeros(3), 0.0, {}, "weights must be a non-empty square"),
        (np.zeros((0, 0)), 0.0, {}, "weights must be a non-empty square"),
        ([["a", "b"], ["c", "d"]], 0.0, {}, "weights must be a numeric"),
        (-RING, 0.0, {}, "weights must be non-negative"),
        (np.where(RING > 0, np.nan, 0.0), 0.0, {}, "weights must be finite"),
        (np.where(RING > 0, np.inf, 0.0), 0.0, {}, "weights must be finite"),
        (RING + np.eye(3), 0.0, {}, "weights must have a zero diagonal"),
        (RING, 0.0123, {}, "delays must be whole numbers of control periods"),
        (RING, -0.005, {}, "delays must be non-negative"),
        (RING, np.zeros((2, 2)), {}, r"delays must be a scalar or an \(3, 3\)"),
        (RING, np.zeros(3), {}, r"delays must be a scalar or an \(3, 3\)"),
        (RING, np.nan, {}, "delays must be finite"),
        (RING, "x", {}, "delays must be a numeric"),
        (RING, 0.5, {"dt": 0.0}, "dt must be"),
        (RING, 0.5, {"dt": -0.005}, "dt must be"),
        (np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0.0]]), 0.0, {}, "no directed spanning tree"),
        (np.zeros((3, 3)), 0.0, {}, "no directed spanning tree"),
    ],
)
def test_network_validation(weights, delays, kwargs, match):
    with pytest.raises(ValueError, match=match):
        Network(weights, delays, **kwargs)


def test_delay_not_whole_period_names_edge():
    T = np.zeros((3, 3))
    T[1, 0] = 0.0123
    with pytest.raises(ValueError, match=r"T\[1,0\]"):
        Network(RING, T)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: Network.ring(1), "n must be an integer >= 2"),
        (lambda: Network.chain(0), "n must be"),
        (lambda: Network.chain(2.5), "n must be"),
        (lambda: Network.star(4, hub=4), "hub"),
        (lambda: Network.from_edges(3, [(0, 3)]), "edge endpoints"),
        (lambda: Network.from_edges(3, [(0,)]), "edge must be"),
        (lambda: Network.from_edges(3, [(1, 0), (2, 1)], delay=0.0031), "whole numbers"),
        (lambda: Network.random(4, 0, p=1.5), "p must"),
        (lambda: Network.random(4, 0, weight_range=(0.0, 1.0)), "weight_range"),
        (lambda: Network.random(4, 0, delay_steps_range=(3, 1)), "delay_steps_range"),
    ],
)
def test_builder_validation(call, match):
    with pytest.raises(ValueError, match=match):
        call()
