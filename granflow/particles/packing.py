"""Initial states: bidisperse mobile disks, frozen-particle walls, random insertion.

Layout of every particle array of the engine: mobile disks ``[0, N)``, bottom-wall disks
``[N, N + N_b)``, top-wall disks ``[N + N_b, N + N_b + N_t)``. Wall disks have their centres on
the lines ``y = 0`` (bottom) and ``y = H`` (top); ``H`` is the layer height (units ``a``).
"""

from __future__ import annotations

import math

import attrs
import numpy as np
from numba import njit

from granflow.errors import SceneError
from granflow.particles.config import species_fractions


@attrs.frozen
class Layout:
    """Sizes of the three particle groups and the box width."""

    n_mobile: int
    n_bottom: int
    n_top: int
    width: float

    @property
    def n_total(self) -> int:
        return self.n_mobile + self.n_bottom + self.n_top

    @property
    def top_start(self) -> int:
        return self.n_mobile + self.n_bottom


def mobile_radii(count: int, radii: tuple[float, float], large_area_share: float, rng):
    """Radii of ``count`` mobile disks, the large ones holding ``large_area_share`` of the area.

    The number of large disks is the nearest integer to the exact fraction; the order is
    random (from ``rng``).
    """
    x_l = species_fractions(radii, large_area_share)
    n_l = min(count - 1, max(1, round(x_l * count)))
    r = np.full(count, radii[0])
    r[:n_l] = radii[1]
    rng.shuffle(r)
    return r


@njit(cache=True)
def _insert(radii, width, y_lo, y_hi, uniforms, max_tries):
    """Random sequential insertion of disks in ``[0, width) x [y_lo + r, y_hi - r]``.

    ``uniforms`` supplies the random numbers (two per try). Returns positions and the number
    placed (less than ``len(radii)`` if ``max_tries`` is exhausted).
    """
    n = radii.shape[0]
    pos = np.zeros((n, 2))
    u = 0
    placed = 0
    for i in range(n):
        ok = False
        for _ in range(max_tries):
            if u + 2 > uniforms.shape[0]:
                return pos, placed
            x = uniforms[u] * width
            y = y_lo + radii[i] + uniforms[u + 1] * (y_hi - y_lo - 2 * radii[i])
            u += 2
            ok = True
            for j in range(placed):
                dx = x - pos[j, 0]
                dx -= width * np.rint(dx / width)
                dy = y - pos[j, 1]
                s = radii[i] + radii[j]
                if dx * dx + dy * dy < s * s:
                    ok = False
                    break
            if ok:
                pos[i, 0] = x
                pos[i, 1] = y
                placed += 1
                break
        if not ok:
            return pos, placed
    return pos, placed


def random_insertion(radii, width, y_lo, y_hi, rng, max_tries=2000):
    """Non-overlapping random positions for ``radii`` in the band ``[y_lo, y_hi]``.

    Large disks go first. Raises :class:`SceneError` if the band is too crowded.
    """
    order = np.argsort(-radii, kind="stable")
    uniforms = rng.random(2 * max_tries * len(radii) // 4 + 2 * max_tries)
    pos_sorted, placed = _insert(radii[order], width, y_lo, y_hi, uniforms, max_tries)
    if placed < len(radii):
        raise SceneError(
            "particles.count", "a count that fits the insertion box", len(radii), "too crowded"
        )
    pos = np.empty_like(pos_sorted)
    pos[order] = pos_sorted
    return pos


def initial_state(
    count,
    width,
    radii,
    large_area_share,
    seed,
    top_wall,
    bottom_wall,
    phi_target=0.78,
    insertion_fraction=0.45,
):
    """A random layer between two rough walls, of shrunk disks to be grown in place.

    The walls (built by the wall laws, :meth:`granflow.laws.walls.Wall.frozen_disks`) are
    ``H`` apart, with ``H`` such that the full-size layer has area fraction ``phi_target``
    (:func:`granflow.particles.measure.area_fraction`); the mobile disks are inserted without
    overlap at radii shrunk by ``shrink`` so that they fill ``insertion_fraction`` of the band
    between the walls.

    Returns ``(layout, radii_all, pos_all, top_base_x, H, shrink)``: every particle's
    full-size radius and position (walls included, top-wall centres at ``y = H``), and the
    top wall's x positions at zero horizontal offset.
    """
    rng = np.random.default_rng(seed)
    r_mob = mobile_radii(count, radii, large_area_share, rng)
    xb, rb = bottom_wall.frozen_disks(width, radii, rng)
    xt, rt = top_wall.frozen_disks(width, radii, rng)
    area = math.pi * float(np.sum(r_mob**2))
    area_walls = 0.5 * math.pi * float(np.sum(rb**2) + np.sum(rt**2))
    r_wall = max(rb.max(), rt.max())
    H = (area + area_walls) / (width * phi_target)
    band = H - 2 * r_wall
    shrink = min(1.0, math.sqrt(insertion_fraction * width * band / area))
    pos_mob = random_insertion(shrink * r_mob, width, r_wall, H - r_wall, rng)
    layout = Layout(count, len(xb), len(xt), float(width))
    radii_all = np.concatenate([r_mob, rb, rt])
    pos = np.zeros((layout.n_total, 2))
    pos[:count] = pos_mob
    pos[count : count + len(xb), 0] = xb
    pos[layout.top_start :, 0] = xt
    pos[layout.top_start :, 1] = H
    return layout, radii_all, pos, xt.copy(), H, shrink
