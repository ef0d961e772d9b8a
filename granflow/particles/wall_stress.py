"""Shear stress at the walls and the drag moment of the particle layer (for mu(J)).

Conventions as :mod:`granflow.particles.measure` (engine units: lengths in ``a``, 2D stresses
as forces per length in ``eta_f gammadot a``). A pair ``(i, j)`` of the pair list has
``i < j``, so in a mobile–wall pair ``j`` is the wall disk and ``fpair`` is the force *on the
wall disk* by the mobile disk. Bottom-wall centres sit at ``y = 0``, top-wall centres at
``y = H``.

- shear stress on the top wall ``tau_top = -(1/l_x) sum_top F_x`` (the mobile disks hold the
  wall back: ``tau_top > 0`` in steady shear), on the bottom wall
  ``tau_bottom = +(1/l_x) sum_bottom F_x`` (they drag it along);
- drag on mobile disk ``i``: ``f^D_i = -F_i`` (its pair-force balance), so the horizontal
  momentum balance of the mobile disks is ``tau_bottom - tau_top = (1/l_x) sum_i f^D_x,i``;
- the depth-averaged contact virial ``tau_vir = -(1/(l_x H)) sum r_y F_x`` (all pairs, walls
  included) obeys, exactly at every instant,

      tau_vir = tau_top + (1/(l_x H)) sum_i y_i f^D_x,i,

  i.e. it is the depth average of the particle shear stress ``sigma_xy(y)``, whose value at
  the top wall is ``tau_top`` and which changes across the layer by the drag density
  (``d sigma_xy / dy = -f^D_x`` per area). The second term is the drag moment.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def wall_shear_forces(pairs, fpair, n_mobile, top_start):
    """``(F_top_x, F_bottom_x)``: horizontal force of the mobile disks on the top-wall disks
    (``j >= top_start``) and on the bottom-wall disks (``n_mobile <= j < top_start``).

    Units: ``eta_f gammadot a^2`` (a force); divide by ``l_x`` for a stress.
    """
    top = 0.0
    bottom = 0.0
    for p in range(pairs.shape[0]):
        j = pairs[p, 1]
        if j >= top_start:
            top += fpair[p, 0]
        elif j >= n_mobile:
            bottom += fpair[p, 0]
    return top, bottom


@njit(cache=True)
def drag_moment(pos, drag, n_mobile):
    """``(sum_i f^D_x,i, sum_i y_i f^D_x,i)`` over the mobile disks (``drag``: force on each
    mobile disk by the fluid, ``(n_mobile, 2)``)."""
    s0 = 0.0
    s1 = 0.0
    for i in range(n_mobile):
        s0 += drag[i, 0]
        s1 += pos[i, 1] * drag[i, 0]
    return s0, s1


@njit(cache=True)
def slab_drag_density(pos, drag, n_mobile, width, edges):
    """Horizontal drag force per area in each slab ``[edges[k], edges[k+1]]`` (disks binned by
    centre; those outside the edges go to the end slabs). Units ``eta_f gammadot``."""
    ns = edges.shape[0] - 1
    out = np.zeros(ns)
    for i in range(n_mobile):
        y = pos[i, 1]
        k = 0
        while k < ns - 1 and y >= edges[k + 1]:
            k += 1
        out[k] += drag[i, 0]
    for k in range(ns):
        out[k] /= width * (edges[k + 1] - edges[k])
    return out


def wall_stresses(pos, pairs, fpair, force, n_mobile, top_start, width, H):
    """``dict`` of the shear stresses of one configuration (drag-only force balance):
    ``tau_top``, ``tau_bottom``, ``tau_virial``, ``drag_total`` (``(1/l_x) sum f^D_x``) and
    ``drag_moment`` (``(1/(l_x H)) sum y_i f^D_x,i``), all in ``eta_f gammadot`` (per length).

    ``force``: total pair force on every disk (``force[:n_mobile]`` balances the drag).
    """
    from granflow.particles import measure

    f_top, f_bot = wall_shear_forces(pairs, fpair, n_mobile, top_start)
    drag = -np.ascontiguousarray(force[:n_mobile])
    d0, d1 = drag_moment(pos, drag, n_mobile)
    _, syx = measure.virial_sums(pos, pairs, fpair, width)
    return {
        "tau_top": -f_top / width,
        "tau_bottom": f_bot / width,
        "tau_virial": -syx / (width * H),
        "drag_total": d0 / width,
        "drag_moment": d1 / (width * H),
    }
