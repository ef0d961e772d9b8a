"""Short-range regularised lubrication between two spheres of a monolayer (leading order).

The particles are spheres of radius ``a_i`` whose centres move in the x-y plane and which rotate
about z, so a pair has six degrees of freedom ``(u_ix, u_iy, omega_i, u_jx, u_jy, omega_j)``.
Engine units: length ``a`` (mean radius), ``eta_f = 1``, time ``1/gammadot``; resistances are
those of spheres (Stokes drag ``6 pi a_i``), so they share the engine's force unit whatever
name it is given (``eta_f gammadot a^2`` for a sphere; the engine's 2-D "per unit depth" reading
divides every force, drag and lubrication alike, by the same ``a``). Paper appendix A; Mari et
al. 2014.

Resistance functions (Jeffrey & Onishi 1984; Jeffrey 1992), leading order in the reduced gap
``xi = 2 r / (a_i + a_j) - 2``, regularised as in Mari et al. (2014) with ``delta = 1e-3``:

- squeeze, ``X^A_11 = 6 pi a_i * 2 lam^2/(1+lam)^3 * L``, ``lam = a_j/a_i``, ``L = 1/(xi+delta)``;
  written symmetrically, ``xa = 12 pi a_i^2 a_j^2 / (a_i+a_j)^3 * L`` (equal spheres: the force
  ``-(3 pi/2) a^2 (dU.n)/(h + delta a)``);
- shear, ``Y^A_11 = 6 pi a_i * 4 lam (2+lam+2 lam^2) / (15 (1+lam)^3) * ln L``;
- translation-rotation, ``Y^B_11 = 4 pi a_i^2 * (-lam (4+lam) / (5 (1+lam)^2)) * ln L``, and for
  sphere j the same with ``i <-> j``;
- rotation, ``Y^C_11 = 8 pi a_i^3 * 2 lam / (5 (1+lam)) * ln L`` and
  ``Y^C_12 = pi (a_i+a_j)^3 * 4 lam^2 / (5 (1+lam)^4) * ln L``.

The leading-order ``X^A_12, Y^A_12, Y^B_12`` follow from translation invariance; the block
annihilates the rigid translations and the rigid rotation of the pair about its contact geometry
(separation ``a_i + a_j``), and is positive semi-definite. The imposed-flow forces
``R_FE : E_inf`` (Jeffrey 1992: ``X^G, Y^G, Y^H`` at leading order) are exactly this block
applied to the affine straining velocities ``E_inf . x`` of the two centres at contact distance
(checked against the tabulated ``X^G, Y^G, Y^H`` in the tests), so the lubrication force on a pair
is ``-R_lub (U - U_inf) + R_FE : E_inf``. Likewise the pair's leading-order stresslet
(``-R_SU (U - U_inf) + R_SE : E_inf`` summed over the two spheres; ``R_SU = R_FE^T``, and the
``X^M, Y^M`` terms checked in the tests) is the force dipole ``-(a_i + a_j) sym(n (x) F_j)`` of
the pair's lubrication force ``F_j`` on ``j``, at contact distance: the particle stress of the
lubrication follows from the pair forces as for the contacts.

Cut-off and contact. The pair is active for ``xi < xi_c`` (``xi_c = 0.5``). With
``continuous=True`` (the default) the gap functions are shifted so that they vanish at the cut-off,
``L = 1/(xi+delta) - 1/(xi_c+delta)`` and ``ln L -> ln((xi_c+delta)/(xi+delta))``: the singular
terms are unchanged, the O(1) terms (which the leading-order model does not contain anyway) change
by a constant, and no force jumps when a pair crosses the cut-off. ``continuous=False`` gives the
unshifted Mari et al. forms, which jump at ``xi_c``. In contact (``xi <= 0``) the lubrication is
frozen at zero gap, ``L = 1/delta`` (shifted likewise), and acts as the contact dashpot.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Regularisation of the gap (Mari et al. 2014), in units of the mean pair radius.
DELTA = 1.0e-3
#: Largest reduced gap at which the lubrication acts.
GAP_CUTOFF = 0.5


@njit(cache=True)
def gap_functions(xi, delta, xi_c, continuous):
    """Regularised gap functions ``(L, ln L)`` at reduced gap ``xi`` (dimensionless).

    ``L = 1/(max(xi, 0) + delta)``; both are shifted to vanish at ``xi_c`` when ``continuous``;
    both are 0 for ``xi >= xi_c``.
    """
    if xi >= xi_c:
        return 0.0, 0.0
    x = xi if xi > 0.0 else 0.0
    inv = 1.0 / (x + delta)
    log_l = -math.log(x + delta)
    if continuous:
        inv -= 1.0 / (xi_c + delta)
        log_l += math.log(xi_c + delta)
    return inv, log_l


@njit(cache=True)
def pair_coefficients(ai, aj, lub, log_lub):
    """Dimensional leading-order resistance coefficients of a pair (engine units).

    Parameters
    ----------
    ai, aj : float
        Radii of spheres i and j (units of ``a``).
    lub, log_lub : float
        The gap functions ``L`` and ``ln L`` from :func:`gap_functions`.

    Returns
    -------
    xa, ya, yb_i, yb_j, yc_ii, yc_ij, yc_jj : float
        Squeeze (``X^A_11 = -X^A_12``), shear (``Y^A_11 = -Y^A_12``), translation-rotation
        coupling of each sphere (``Y^B_11 = -Y^B_12`` for i, ``Y^B_21 = -Y^B_22`` for j) and
        rotation (``Y^C_11, Y^C_12, Y^C_22``), in ``eta_f a`` (xa, ya), ``eta_f a^2`` (yb) and
        ``eta_f a^3`` (yc), all written symmetrically in ``(a_i, a_j)`` so that swapping the two
        spheres gives bit-identical numbers.
    """
    s = ai + aj
    s2 = s * s
    pi = math.pi
    p = ai * aj  # symmetric building blocks: the swap i <-> j is exact in floating point
    q = ai * ai + aj * aj
    xa = 12.0 * pi * (p * p) / (s2 * s) * lub
    ya = 1.6 * pi * p * (2.0 * q + p) / (s2 * s) * log_lub
    yb_i = -0.8 * pi * ai * ai * aj * (4.0 * ai + aj) / s2 * log_lub
    yb_j = -0.8 * pi * aj * aj * ai * (4.0 * aj + ai) / s2 * log_lub
    yc_ii = 3.2 * pi * ai * ai * ai * aj / s * log_lub
    yc_jj = 3.2 * pi * aj * aj * aj * ai / s * log_lub
    yc_ij = 0.8 * pi * (p * p) / s * log_lub
    return xa, ya, yb_i, yb_j, yc_ii, yc_ij, yc_jj


@njit(cache=True)
def fill_pair_block(nx, ny, xa, ya, yb_i, yb_j, yc_ii, yc_ij, yc_jj, out):
    """Write the 6x6 pair resistance block into ``out``.

    Order ``(u_ix, u_iy, omega_i, u_jx, u_jy, omega_j)``; ``n = (nx, ny)`` is the unit vector
    from i to j, ``t = z x n``. The hydrodynamic force/torque on the pair is ``-out @ U'``.
    In the local basis the block reads (Jeffrey & Onishi 1984, eq. 1.6, force-on-fluid sign)
    ``F_n = xa (u_in - u_jn)``, ``F_ti = ya (u_ti - u_tj) - yb_i w_i - yb_j w_j``,
    ``T_i = -yb_i (u_ti - u_tj) + yc_ii w_i + yc_ij w_j``,
    ``T_j = -yb_j (u_ti - u_tj) + yc_ij w_i + yc_jj w_j``.
    """
    tx = -ny
    ty = nx
    nn_xx = xa * nx * nx + ya * tx * tx
    nn_xy = xa * nx * ny + ya * tx * ty
    nn_yy = xa * ny * ny + ya * ty * ty
    # translation-translation: [[A, -A], [-A, A]]
    out[0, 0] = nn_xx
    out[0, 1] = nn_xy
    out[1, 0] = nn_xy
    out[1, 1] = nn_yy
    out[3, 3] = nn_xx
    out[3, 4] = nn_xy
    out[4, 3] = nn_xy
    out[4, 4] = nn_yy
    out[0, 3] = -nn_xx
    out[0, 4] = -nn_xy
    out[1, 3] = -nn_xy
    out[1, 4] = -nn_yy
    out[3, 0] = -nn_xx
    out[4, 0] = -nn_xy
    out[3, 1] = -nn_xy
    out[4, 1] = -nn_yy
    # force on i, j from rotation of i (yb_i) and of j (yb_j)
    out[0, 2] = -yb_i * tx
    out[1, 2] = -yb_i * ty
    out[0, 5] = -yb_j * tx
    out[1, 5] = -yb_j * ty
    out[3, 2] = yb_i * tx
    out[4, 2] = yb_i * ty
    out[3, 5] = yb_j * tx
    out[4, 5] = yb_j * ty
    # torques from translations (the transpose of the above)
    out[2, 0] = out[0, 2]
    out[2, 1] = out[1, 2]
    out[5, 0] = out[0, 5]
    out[5, 1] = out[1, 5]
    out[2, 3] = out[3, 2]
    out[2, 4] = out[4, 2]
    out[5, 3] = out[3, 5]
    out[5, 4] = out[4, 5]
    # rotation-rotation
    out[2, 2] = yc_ii
    out[2, 5] = yc_ij
    out[5, 2] = yc_ij
    out[5, 5] = yc_jj


@njit(cache=True)
def pair_strain_forces(ai, aj, nx, ny, exx, exy, eyy, xa, ya, yb_i, yb_j, out):
    """Write ``R_FE : E_inf`` of the pair, ``(F_ix, F_iy, T_i, F_jx, F_jy, T_j)``, into ``out``.

    Leading order (Jeffrey 1992: ``X^G, Y^G, Y^H``): with ``e = n.E.n``, ``s = t.E.n`` and
    ``c = a_i + a_j``, ``F_i = xa c e n + ya c s t = -F_j``, ``T_i = -yb_i c s``,
    ``T_j = -yb_j c s``. ``E_inf`` is the symmetric rate of strain ``(exx, exy, eyy)`` in
    ``gammadot`` (simple shear ``u = y``: ``exy = 1/2``).
    """
    tx = -ny
    ty = nx
    enx = exx * nx + exy * ny
    eny = exy * nx + eyy * ny
    e = nx * enx + ny * eny
    s = tx * enx + ty * eny
    c = ai + aj
    fn = xa * c * e
    ft = ya * c * s
    fx = fn * nx + ft * tx
    fy = fn * ny + ft * ty
    out[0] = fx
    out[1] = fy
    out[2] = -yb_i * c * s
    out[3] = -fx
    out[4] = -fy
    out[5] = -yb_j * c * s


def pair_resistance(
    ai: float,
    aj: float,
    dx: float,
    dy: float,
    *,
    delta: float = DELTA,
    gap_cutoff: float = GAP_CUTOFF,
    continuous: bool = True,
) -> np.ndarray:
    """The 6x6 lubrication resistance of a pair with centre offset ``(dx, dy) = x_j - x_i``.

    Engine units; see the module docstring for the functions. Returns zeros beyond the cut-off.
    """
    r = math.hypot(dx, dy)
    xi = 2.0 * r / (ai + aj) - 2.0
    lub, log_lub = gap_functions(xi, delta, gap_cutoff, continuous)
    out = np.zeros((6, 6))
    fill_pair_block(dx / r, dy / r, *pair_coefficients(ai, aj, lub, log_lub), out)
    return out


def pair_strain_force(
    ai: float,
    aj: float,
    dx: float,
    dy: float,
    strain_rate: tuple[float, float, float] = (0.0, 0.5, 0.0),
    *,
    delta: float = DELTA,
    gap_cutoff: float = GAP_CUTOFF,
    continuous: bool = True,
) -> np.ndarray:
    """``R_FE : E_inf`` of a pair, ``(F_ix, F_iy, T_i, F_jx, F_jy, T_j)`` (engine units).

    ``strain_rate = (E_xx, E_xy, E_yy)``; the default is the simple shear ``u_inf = (y, 0)``.
    """
    r = math.hypot(dx, dy)
    xi = 2.0 * r / (ai + aj) - 2.0
    lub, log_lub = gap_functions(xi, delta, gap_cutoff, continuous)
    xa, ya, yb_i, yb_j, _, _, _ = pair_coefficients(ai, aj, lub, log_lub)
    out = np.zeros(6)
    pair_strain_forces(ai, aj, dx / r, dy / r, *strain_rate, xa, ya, yb_i, yb_j, out)
    return out


def contact_dashpot(
    ai,
    aj,
    *,
    delta: float = DELTA,
    gap_cutoff: float = GAP_CUTOFF,
    continuous: bool = True,
):
    """Normal dashpot coefficient of a contact: the squeeze resistance frozen at zero gap.

    ``12 pi a_i^2 a_j^2 / (a_i + a_j)^3 * L(0)`` in ``eta_f a`` (numpy-vectorised). Two disks
    with drags ``d_i, d_j`` and a normal spring ``k_n`` then relax their overlap on the time
    ``(d_i d_j / (d_i + d_j) + contact_dashpot) / k_n`` instead of ``d_i d_j / ((d_i + d_j) k_n)``
    with drag only (about 500 times longer for equal disks at ``delta = 1e-3``): the contact
    limit of the time step is that much looser with lubrication.
    """
    ai = np.asarray(ai, dtype=float)
    aj = np.asarray(aj, dtype=float)
    lub0 = 1.0 / delta - (1.0 / (gap_cutoff + delta) if continuous else 0.0)
    return 12.0 * np.pi * ai**2 * aj**2 / (ai + aj) ** 3 * lub0
