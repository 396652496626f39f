"""The planner tree: growth, re-parenting with subtree cost shifts, propagation, against a
brute-force recomputation from parent pointers."""
import numpy as np
import pytest

from kinorrt.planners.tree import Tree


def brute_costs(tree):
    n = tree.n
    out = np.zeros(n)
    for i in range(1, n):
        c, v = 0.0, i
        while v > 0:
            c += tree.edge_cost[v]
            v = tree.parent[v]
        out[i] = c
    return out


def brute_subtree(tree, i):
    n = tree.n
    out = []
    for v in range(n):
        u = v
        while u >= 0 and u != i:
            u = tree.parent[u]
        if u == i:
            out.append(v)
    return sorted(out)


def is_ancestor(tree, a, v):
    while v >= 0:
        if v == a:
            return True
        v = tree.parent[v]
    return False


@pytest.mark.parametrize("seed", range(8))
def test_random_rewires_keep_costs_consistent(seed):
    rng = np.random.default_rng(seed)
    tree = Tree(np.zeros(3), capacity=2)          # forces several doublings
    for _ in range(300):
        if tree.n > 2 and rng.random() < 0.4:
            c = int(rng.integers(1, tree.n))
            p = int(rng.integers(0, tree.n))
            if is_ancestor(tree, c, p):
                continue
            sub = tree.set_edge(c, p, float(rng.uniform(0.1, 2)), 1.0, np.ones(3), 0)
            assert sorted(sub.tolist()) == brute_subtree(tree, c)
        else:
            p = int(rng.integers(0, tree.n))
            tree.add(rng.normal(size=3), p, float(rng.uniform(0.1, 2)), 0.5, np.zeros(3), 1)
        assert tree.max_cost_error() < 1e-12
    np.testing.assert_allclose(tree.cost[:tree.n], brute_costs(tree), rtol=1e-12)
    tree.check_structure()
    for i in rng.integers(0, tree.n, size=10):
        assert sorted(tree.subtree(int(i)).tolist()) == brute_subtree(tree, int(i))
        path = tree.path(int(i))
        assert path[0] == 0 and path[-1] == i
        assert all(tree.parent[b] == a for a, b in zip(path[:-1], path[1:]))


def test_propagate_after_edge_changes():
    rng = np.random.default_rng(3)
    tree = Tree(np.zeros(2))
    for _ in range(200):
        tree.add(np.zeros(2), int(rng.integers(0, tree.n)), 1.0, 1.0, np.zeros(2))
    n = tree.n
    tree.edge_cost[1:n] = rng.uniform(0.1, 3, size=n - 1)
    tree.propagate()
    np.testing.assert_allclose(tree.cost[:n], brute_costs(tree), rtol=1e-12)
    assert tree.max_cost_error() < 1e-12


def test_deep_chain_has_no_recursion_limit():
    tree = Tree(np.zeros(1))
    for i in range(20000):
        tree.add(np.zeros(1), i, 1.0, 1.0, np.zeros(1))
    assert len(tree.subtree(0)) == tree.n
    sub = tree.set_edge(1, 0, 0.5, 1.0, np.zeros(1), 0)
    assert len(sub) == tree.n - 1
    assert tree.cost[tree.n - 1] == pytest.approx(tree.n - 1.5)
    assert len(tree.path(tree.n - 1)) == tree.n


def test_root_and_growth_preserve_data():
    tree = Tree(np.array([1.0, 2.0]), capacity=2)
    ids = [tree.add(np.array([i, -i]), 0, 1.0 + i, 0.1 * i, np.full(2, i), 2, 0.5)
           for i in range(1, 10)]
    assert ids == list(range(1, 10)) and tree.cap >= 10
    assert tree.parent[0] == -1 and tree.cost[0] == 0 and list(tree.states[0]) == [1, 2]
    assert tree.states[5].tolist() == [5, -5] and tree.kind[5] == 2
    assert sorted(tree.children(0)) == ids
    tree.check_structure()
