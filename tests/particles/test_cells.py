"""Pair lists: every close pair found (periodic in x), sorted, springs carried over."""

from __future__ import annotations

import numpy as np

from granflow.particles import cells


def brute_force(pos, n_mobile, width, reach):
    out = []
    n = len(pos)
    for i in range(n):
        for j in range(i + 1, n):
            if i >= n_mobile and j >= n_mobile:
                continue
            dx = pos[j, 0] - pos[i, 0]
            dx -= width * np.rint(dx / width)
            dy = pos[j, 1] - pos[i, 1]
            if dx * dx + dy * dy < reach * reach:
                out.append((i, j))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def test_cell_list_finds_exactly_the_pairs_of_a_brute_force_search(rng):
    width, reach = 17.3, 2.9
    pos = np.column_stack([rng.uniform(0, width, 400), rng.uniform(0, 23.0, 400)])
    pairs = cells.neighbour_pairs(pos, 350, width, reach)
    assert np.array_equal(pairs, brute_force(pos, 350, width, reach))


def test_pair_list_grows_its_capacity_in_a_crowded_box(rng):
    width, reach = 10.0, 3.0
    pos = np.column_stack([rng.uniform(0, width, 300), rng.uniform(0, 6.0, 300)])
    pairs = cells.neighbour_pairs(pos, 300, width, reach)
    assert len(pairs) > 8 * 300
    assert np.array_equal(pairs, brute_force(pos, 300, width, reach))


def test_springs_follow_their_pair_into_the_new_list_and_new_pairs_start_at_zero():
    old = np.array([[0, 3], [1, 2], [2, 5]], dtype=np.int64)
    xi = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    new = np.array([[0, 1], [1, 2], [2, 5], [3, 4]], dtype=np.int64)
    carried = cells.carry_springs(old, xi, new, 6)
    assert np.array_equal(carried, [[0, 0], [3, 4], [5, 6], [0, 0]])
