"""The compiled pair searches give what a k-d tree / brute force gives, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from ftcbf_mj import proximity
from ftcbf_mj.experiments.bench import circle_tiles


def _clouds():
    rng = np.random.default_rng(0)
    for n in (2, 3, 10, proximity.BRUTE_FORCE_N, proximity.BRUTE_FORCE_N + 1, 300, 3000):
        yield circle_tiles(n, seed=1)[0] + rng.normal(0, 0.5, (n, 2))
        yield rng.uniform(-3, 3, (n, 2)) * (1 + n / 50)
    yield np.array([[0.0, 0.0], [1e5, 0.0], [1e5, 1.0]] + [[float(i), 3.0] for i in range(70)])  # a sparse grid
    yield np.zeros((80, 2)) + np.arange(80)[:, None] * [1.5, 0.0]  # points exactly 1.5 apart


def _kd_directed(x, radius):
    und = cKDTree(x).query_pairs(float(np.max(radius)), output_type="ndarray")
    both = np.concatenate([und, und[:, ::-1]], axis=0)
    d2 = np.sum((x[both[:, 0]] - x[both[:, 1]]) ** 2, axis=1)
    both = both[d2 <= radius[both[:, 0]] ** 2]
    return both[np.lexsort((both[:, 1], both[:, 0]))]


@pytest.mark.parametrize("k", range(16))
def test_pairs_and_nearest_match_a_kd_tree(k):
    x = list(_clouds())[k]
    n = len(x)
    radius = np.full(n, 1.5)
    radius[::3] = 2.5
    np.testing.assert_array_equal(proximity.directed_pairs(x, radius), _kd_directed(x, radius))
    und = cKDTree(x).query_pairs(2.35, output_type="ndarray")
    und = und[np.lexsort((und[:, 1], und[:, 0]))] if len(und) else np.zeros((0, 2), np.int64)
    np.testing.assert_array_equal(proximity.undirected_pairs(x, 2.35), und)
    d, _ = cKDTree(x).query(x, k=2)
    np.testing.assert_array_equal(proximity.nearest_distances(x), d[:, 1])


def test_substep_minima_split_by_avoiding_agents():
    rng = np.random.default_rng(5)
    sub = rng.uniform(0, 5, (5, 20, 2))
    pairs = np.array([(i, j) for i in range(20) for j in range(i + 1, 20)])
    avoids = np.arange(20) % 3 != 0
    cov, unc = proximity.substep_minima(sub, pairs, avoids)
    d = np.linalg.norm(sub[:, pairs[:, 0]] - sub[:, pairs[:, 1]], axis=2).min(axis=0)
    c = avoids[pairs[:, 0]] | avoids[pairs[:, 1]]
    assert cov == d[c].min() and unc == d[~c].min()
    assert proximity.substep_minima(sub, np.zeros((0, 2), np.int64), avoids) == (np.inf, np.inf)


def test_fewer_than_two_points():
    one = np.zeros((1, 2))
    assert proximity.directed_pairs(one, np.ones(1)).shape == (0, 2)
    assert proximity.undirected_pairs(one, 1.0).shape == (0, 2)
    assert proximity.nearest_distances(one).tolist() == [np.inf]
