"""Cell lists and the Verlet pair list, periodic in x (O(N) build).

The pair list holds every pair ``i < j`` closer than ``cutoff + skin`` at build time, except
wall-wall pairs (both indices ``>= n_mobile``). It is sorted by ``(i, j)``, so the force
accumulation order, and hence the result, is a function of the positions alone.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def build_pairs(pos, n_mobile, width, reach, capacity):
    """Pairs closer than ``reach`` (centre distance), sorted by ``i * n + j``.

    Parameters
    ----------
    pos : (n, 2) float array
        Centres (units a); x is periodic with period ``width``.
    n_mobile : int
        Particles ``>= n_mobile`` are frozen wall disks; pairs among them are skipped.
    reach : float
        Pair-list radius ``cutoff + skin``.
    capacity : int
        Room for pairs; if more are found the function returns ``count > capacity`` and the
        caller calls again with a larger capacity.

    Returns
    -------
    pairs : (count, 2) int64 array, or an empty array when the capacity was too small
    count : int
    """
    n = pos.shape[0]
    # cells at least ``reach`` wide (the caller guarantees width >= 3 reach)
    ncx = max(3, int(width // reach))
    cw = width / ncx
    ymin = pos[0, 1]
    ymax = pos[0, 1]
    for i in range(n):
        ymin = min(ymin, pos[i, 1])
        ymax = max(ymax, pos[i, 1])
    ncy = max(1, int((ymax - ymin) // reach))
    ch = max((ymax - ymin) / ncy, 1e-12)
    ncell = ncx * ncy
    cell_of = np.empty(n, np.int64)
    counts = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        x = pos[i, 0] - width * np.floor(pos[i, 0] / width)
        cx = min(ncx - 1, int(x / cw))
        cy = min(ncy - 1, max(0, int((pos[i, 1] - ymin) / ch)))
        c = cy * ncx + cx
        cell_of[i] = c
        counts[c + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    order = np.empty(n, np.int64)
    fill = counts[:-1].copy()
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    keys = np.empty(capacity, np.int64)
    count = 0
    r2 = reach * reach
    for i in range(n):
        c = cell_of[i]
        cx = c % ncx
        cy = c // ncx
        for ddy in range(-1, 2):
            yy = cy + ddy
            if yy < 0 or yy >= ncy:
                continue
            for ddx in range(-1, 2):
                xx = (cx + ddx) % ncx
                cc = yy * ncx + xx
                for k in range(counts[cc], counts[cc + 1]):
                    j = order[k]
                    if j <= i or (i >= n_mobile and j >= n_mobile):
                        continue
                    dx = pos[j, 0] - pos[i, 0]
                    dx -= width * np.rint(dx / width)
                    dy = pos[j, 1] - pos[i, 1]
                    if dx * dx + dy * dy < r2:
                        if count < capacity:
                            keys[count] = i * n + j
                        count += 1
    if count > capacity:
        return np.empty((0, 2), np.int64), count
    keys = np.sort(keys[:count])
    pairs = np.empty((count, 2), np.int64)
    for p in range(count):
        pairs[p, 0] = keys[p] // n
        pairs[p, 1] = keys[p] % n
    return pairs, count


@njit(cache=True)
def carry_springs(old_pairs, old_xi, new_pairs, n):
    """Tangential springs of the new pair list, carried over from the old one (else zero).

    Both lists are sorted by ``i * n + j``; a merge walk matches them in O(M).
    """
    new_xi = np.zeros((new_pairs.shape[0], 2))
    a = 0
    m_old = old_pairs.shape[0]
    for p in range(new_pairs.shape[0]):
        key = new_pairs[p, 0] * n + new_pairs[p, 1]
        while a < m_old and old_pairs[a, 0] * n + old_pairs[a, 1] < key:
            a += 1
        if a < m_old and old_pairs[a, 0] * n + old_pairs[a, 1] == key:
            new_xi[p, 0] = old_xi[a, 0]
            new_xi[p, 1] = old_xi[a, 1]
    return new_xi


def neighbour_pairs(pos, n_mobile, width, reach):
    """:func:`build_pairs` with automatic capacity (about 8 pairs per particle to start)."""
    capacity = max(64, 8 * pos.shape[0])
    while True:
        pairs, count = build_pairs(pos, n_mobile, width, reach, capacity)
        if count <= capacity:
            return pairs
        capacity = int(count * 1.25) + 16


def top_wall_pairs(pairs, top_start):
    """Indices of the pairs touching the top wall (``j >= top_start``; ``i`` is mobile)."""
    return np.flatnonzero(pairs[:, 1] >= top_start).astype(np.int64)
