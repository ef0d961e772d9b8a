"""Random dense bidisperse packings between two frozen-particle walls (test/benchmark helper).

Not the engine's preparation (that is :mod:`granflow.particles.packing`): a simple overlap
relaxation that gives the resistance-matrix tests and benchmark realistic contact networks.
Radii ``a_s`` and ``1.4 a_s`` with equal area shares (1.96 small per large), number-mean radius
1. Mobile disks fill ``0 < y < H`` in a periodic box of width ``l_x``; the bottom wall's centres
are on ``y = 0`` and the top wall's on ``y = H``. The relaxation runs with every radius
perturbed by a random factor ``1 + u``, ``u`` uniform in ``[-jitter, jitter]``, and stops when
no perturbed pair overlaps by more than ``tol`` (1e-4): the true radii then have a continuum of
gaps and overlaps up to about ``jitter`` times the diameter around the contact network.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

SIZE_RATIO = 1.4
SMALL_PER_LARGE = SIZE_RATIO**2  # equal area shares


def bidisperse_radii(n: int, rng) -> np.ndarray:
    n_large = round(n / (1.0 + SMALL_PER_LARGE))
    r = np.ones(n)
    r[:n_large] = SIZE_RATIO
    rng.shuffle(r)
    return r / r.mean()


def _wall(width: float, y: float, rng) -> tuple[np.ndarray, np.ndarray]:
    xs, rs = [], []
    x = 0.0
    a_s = 1.0 / (1.0 + (SIZE_RATIO - 1.0) / (1.0 + SMALL_PER_LARGE))
    while True:
        a = a_s * (SIZE_RATIO if rng.random() < 0.5 else 1.0)
        if x + 2 * a > width:
            break
        xs.append(x + a)
        rs.append(a)
        x += 2 * a
    xs = np.array(xs) * (width / x)  # spread the last gap over the wall
    return np.column_stack([xs, np.full(len(xs), y)]), np.array(rs)


def dense_packing(
    n_mobile: int,
    phi: float,
    rng,
    *,
    jitter: float = 0.02,
    aspect: float = 1.0,
    width: float | None = None,
    max_iter: int = 20000,
    tol: float = 1e-4,
):
    """A relaxed dense packing: ``(pos, radii, n_mobile, top_start, width, height)``.

    ``phi`` is the area fraction of the mobile disks between the walls' surfaces (``width`` by
    ``height - 2``); ``aspect`` is about ``height / width``
    (or give ``width``, the box width in ``a``).
    """
    r_mob = bidisperse_radii(n_mobile, rng)
    area = np.pi * np.sum(r_mob**2) / phi
    if width is None:
        width = np.sqrt(area / aspect)
    height = area / width + 2.0  # the walls' half disks take about one radius at each end
    pb, rb = _wall(width, 0.0, rng)
    pt, rt = _wall(width, height, rng)
    pos = np.empty((n_mobile, 2))
    pos[:, 0] = rng.uniform(0, width, n_mobile)
    pos[:, 1] = rng.uniform(2.4, height - 2.4, n_mobile)
    r_relax = r_mob * (1.0 + rng.uniform(-jitter, jitter, n_mobile))
    allpos = np.vstack([pos, pb, pt])
    rad_relax = np.concatenate([r_relax, rb, rt])
    n_all = allpos.shape[0]
    reach = 2.0 * rad_relax.max() + 0.5  # Verlet skin 0.5, list rebuilt every 10 sweeps
    box = np.array([width, 4.0 * height + 10.0])
    for it in range(max_iter):
        if it % 10 == 0:
            shifted = allpos.copy()
            shifted[:, 0] %= width
            shifted[:, 1] += 1.5 * height + 5.0
            cand = cKDTree(shifted, boxsize=box).query_pairs(reach, output_type="ndarray")
            cand = cand[(cand[:, 0] < n_mobile) | (cand[:, 1] < n_mobile)]
            ci, cj = cand[:, 0], cand[:, 1]
            csum = rad_relax[ci] + rad_relax[cj]
        d = allpos[cj] - allpos[ci]
        d[:, 0] -= width * np.rint(d[:, 0] / width)
        r = np.sqrt(np.sum(d * d, axis=1))
        ov = csum - r
        hit = ov > 0
        if not np.any(hit) or ov[hit].max() < tol:
            break
        i, j, d, r, ov = ci[hit], cj[hit], d[hit], r[hit], ov[hit]
        f = (0.55 * ov / r)[:, None] * d
        for k in range(2):
            disp = np.bincount(j, f[:, k], n_all) - np.bincount(i, f[:, k], n_all)
            allpos[:n_mobile, k] += disp[:n_mobile]
        allpos[:n_mobile, 0] %= width
        np.clip(allpos[:n_mobile, 1], 1.0, height - 1.0, out=allpos[:n_mobile, 1])
    pos_all = allpos.copy()
    rad_all = np.concatenate([r_mob, rb, rt])
    return pos_all, rad_all, n_mobile, n_mobile + len(rb), width, height


def pair_list(pos, radii, n_mobile, width, gap_cutoff=0.5):
    """Pairs ``(m, 2)`` (``i < j``, not both walls) with reduced gap below ``gap_cutoff``."""
    height = pos[:, 1].max() - pos[:, 1].min()
    shifted = pos.copy()
    shifted[:, 0] %= width
    shifted[:, 1] += -pos[:, 1].min() + height + 5.0
    reach = (1.0 + gap_cutoff / 2.0) * 2.0 * radii.max()
    box = np.array([width, 3.0 * height + 10.0])
    pairs = cKDTree(shifted, boxsize=box).query_pairs(reach, output_type="ndarray")
    pairs = np.sort(pairs, axis=1)
    pairs = pairs[pairs[:, 0] < n_mobile]
    i, j = pairs[:, 0], pairs[:, 1]
    d = pos[j] - pos[i]
    d[:, 0] -= width * np.rint(d[:, 0] / width)
    xi = 2.0 * np.sqrt(np.sum(d * d, axis=1)) / (radii[i] + radii[j]) - 2.0
    pairs = pairs[xi < gap_cutoff]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return np.ascontiguousarray(pairs[order], dtype=np.int64)


def set_extreme_gaps(pos, radii, pairs, n_mobile, width, rng, n_tiny=5, tiny=1e-8):
    """Move a few mobile disks along their line of centres so that ``n_tiny`` pairs have
    reduced gap ``tiny`` exactly (other gaps change slightly). Returns the pair indices."""
    chosen = []
    used = set()
    for p in rng.permutation(len(pairs)):
        i, j = pairs[p]
        if j >= n_mobile or i in used or j in used:
            continue
        d = pos[j] - pos[i]
        d[0] -= width * np.rint(d[0] / width)
        r = np.hypot(*d)
        if abs(r / (radii[i] + radii[j]) - 1.0) > 2e-3:  # only near-contacts: a tiny move
            continue
        target = (radii[i] + radii[j]) * (1.0 + tiny / 2.0)
        pos[j] = pos[i] + d * (target / r)
        pos[j, 0] %= width
        used.update((i, j))
        chosen.append(p)
        if len(chosen) == n_tiny:
            break
    return np.array(chosen, dtype=np.int64)
