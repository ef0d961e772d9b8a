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
is ``-R_lub (U - U_inf) + R_FE : E_inf``.

Stresslets (:func:`stresslet_coefficients`, :func:`pair_stresslets`,
:func:`lubrication_stresslets`). Each sphere of a pair carries the hydrodynamic stresslet
``S = -R_SU (U - U_inf) + R_SE : E_inf`` (Jeffrey 1992 notation ``S^a = sum_b [G^ab (U_inf - U_b)
+ H^ab (Omega_inf - Omega_b) + M^ab : E_inf]``), with the leading singular terms of Jeffrey
(1992, eqs. 19b, 27b, 35b, 48b, 64b; corrected forms in Townsend 2018, arXiv:1802.08226), as
LF_DEM computes them (Mari et al. 2014, appendix; ``Lubrication::pairVelocityStresslet`` and
``pairStrainStresslet``, ``LubricationFunctions.h``):
``X^G_11 = 3 lam^2/(1+lam)^3 L``, ``Y^G_11 = lam (4 - lam + 7 lam^2)/(10 (1+lam)^3) ln L``
(``G_12 = -G_11`` with the ``a_i`` scaling), ``Y^H_11 = lam (2 - lam)/(10 (1+lam)^2) ln L``,
``Y^H_12 = lam^2 (1 + 7 lam)/(20 (1+lam)^2) ln L``, ``X^M_11 = 6 lam^2/(5 (1+lam)^3) L``,
``X^M_12 = 6 lam^3/(5 (1+lam)^3) L``, ``Y^M_11 = 6 lam (1 - lam + 4 lam^2)/(25 (1+lam)^3) ln L``,
``Y^M_12 = 3 lam^2 (7 - 10 lam + 7 lam^2)/(50 (1+lam)^3) ln L``; dimensional factors
``4 pi a_i^2`` (G), ``8 pi a_i^3`` (H), ``20 pi a_i^3 / 3`` (M), sphere j by ``lam -> 1/lam``
(``X^G, Y^G`` change sign, being odd in ``n``). As in LF_DEM the trace-removal terms are dropped
(the stresslets are *not* traceless: their trace is the particle pressure of the pair), and the
same regularised gap functions, cut-off and contact damping as the forces are used. (LF_DEM's
``pairVelocityStresslet`` multiplies the rotation term by ``Y^M`` instead of ``Y^H``, which gives
the same pair sum for equal spheres only; this module uses ``Y^H``, which the symmetry of the
grand resistance matrix, ``R_SU = R_FE^T``, requires: the power identity of the tests.)

In the monolayer, with ``n`` from i to j, ``t = z x n``, ``du = U'_i - U'_j``, ``e = n.E.n`` and
``s_E = t.E.n``::

    S_i = (-xg_i du.n + xm_i e) n n
          + (-yg_i du.t - yh_ii w'_i - yh_ij w'_j + ym_i s_E) (n t + t n)

and the same for j. Three exact properties of these leading terms (tested): ``xm = (a_i+a_j) xg``
and ``ym = (a_i+a_j) yg``, so each sphere's stresslet sees only the pair's relative velocity with
respect to the affine straining motion at contact distance, as the forces do; each sphere's
stresslet vanishes for the rigid motions of the pair (``yg_i (a_i+a_j) = yh_ii + yh_ij``), so a
force-free, torque-free pair has no singular stresslet; and the pair sum ``S_i + S_j`` equals the
force dipole ``-(a_i + a_j) sym(n (x) F_j)`` of the pair's lubrication force ``F_j`` on ``j``
(what the reciprocal theorem asks of ``R_SU = R_FE^T`` and of ``R_SE``). The stresslet therefore
differs from a radius-shared dipole only in how the pair's stresslet is split between its two
spheres (the shear and rotation terms; the squeeze terms split as ``a_i : a_j``).

Cut-off and contact. The pair is active for ``xi < xi_c`` (``xi_c = 0.5``). With
``continuous=True`` (the default) the gap functions are shifted so that they vanish at the cut-off,
``L = 1/(xi+delta) - 1/(xi_c+delta)`` and ``ln L -> ln((xi_c+delta)/(xi+delta))``: the singular
terms are unchanged, the O(1) terms (which the leading-order model does not contain anyway) change
by a constant, and no force jumps when a pair crosses the cut-off. ``continuous=False`` gives the
unshifted Mari et al. forms, which jump at ``xi_c`` (scene key ``particles.lubrication_shift``).

Contact damping (scene key ``particles.contact_damping``). In contact (``xi <= 0``) the gap
functions are frozen at zero gap by default, ``L = 1/delta`` and ``ln L = ln(1/delta)`` (shifted
likewise), and the frozen lubrication acts as the contact dashpot (``contact_lub < 0``, the
argument of :func:`gap_functions`, :data:`FROZEN_CONTACT`). With ``contact_lub = L_c >= 0`` the
squeeze function alone is replaced in contact by the constant ``L_c``, and the log terms (shear,
rotation) stay frozen at contact: LF_DEM's contact model (``ContactDashpot``: a normal dashpot
``4 k_n t_r`` in units of ``6 pi eta a`` times the Jeffrey–Onishi ``g1(lam) = 2 lam^2/(1+lam)^3``,
the tangential one ``ln(1/delta)``). Since the squeeze coefficient here is ``X^A_11 = 6 pi a_i
g1(lam) L`` (:func:`pair_coefficients`: ``12 pi a_i^2 a_j^2/(a_i+a_j)^3 = 6 pi a_i g1``),
:func:`contact_squeeze_function` gives ``L_c = 4 k_n t_r / (6 pi)``, so that the normal dashpot of
a pair is ``8 a_i^2 a_j^2 / (a_i+a_j)^3 k_n t_r`` and, against the spring ``k_n`` on the overlap
(:mod:`granflow.particles.forces`), an equal pair of radius ``a`` relaxes on the time ``a t_r``
(``8 lam^2/(1+lam)^3 a_i t_r`` for unequal radii, 1.13 ``a_s t_r`` at ``lam = 1.4``), plus the
``d_i d_j / ((d_i + d_j) k_n)`` of the Stokes drags. ``L_c`` is proportional to ``k_n``: the
engine evaluates it from the present stiffness wherever the gap functions are evaluated.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Regularisation of the gap (Mari et al. 2014), in units of the mean pair radius.
DELTA = 1.0e-3
#: Largest reduced gap at which the lubrication acts.
GAP_CUTOFF = 0.5
#: ``contact_lub`` of the default contact damping: the gap functions frozen at zero gap
FROZEN_CONTACT = -1.0
#: values of the scene key ``particles.contact_damping``
CONTACT_DAMPINGS = ("lubrication", "relaxation_time")


def contact_squeeze_function(k_n: float, relaxation_time: float | None) -> float:
    """The squeeze gap function in contact, ``L_c = 4 k_n t_r / (6 pi)`` (module docstring).

    ``k_n``: the normal spring constant (engine units, force per overlap); ``relaxation_time``:
    LF_DEM's ``contact_relaxation_time`` ``t_r`` (strain units), or None for the default
    damping (the lubrication frozen at zero gap): then :data:`FROZEN_CONTACT`. The pair's normal
    dashpot is ``12 pi a_i^2 a_j^2/(a_i+a_j)^3 L_c`` (``a k_n t_r`` for equal radii ``a``).
    """
    if relaxation_time is None:
        return FROZEN_CONTACT
    return 4.0 * float(k_n) * float(relaxation_time) / (6.0 * math.pi)


@njit(cache=True)
def gap_functions(xi, delta, xi_c, continuous, contact_lub=-1.0):
    """Regularised gap functions ``(L, ln L)`` at reduced gap ``xi`` (dimensionless).

    ``L = 1/(max(xi, 0) + delta)``; both are shifted to vanish at ``xi_c`` when ``continuous``;
    both are 0 for ``xi >= xi_c``. In contact (``xi <= 0``) both are frozen at zero gap when
    ``contact_lub < 0`` (the default, :data:`FROZEN_CONTACT`); else ``L = contact_lub`` there
    (:func:`contact_squeeze_function`, not shifted) and ``ln L`` stays frozen.
    """
    if xi >= xi_c:
        return 0.0, 0.0
    x = xi if xi > 0.0 else 0.0
    inv = 1.0 / (x + delta)
    log_l = -math.log(x + delta)
    if continuous:
        inv -= 1.0 / (xi_c + delta)
        log_l += math.log(xi_c + delta)
    if contact_lub >= 0.0 and xi <= 0.0:
        inv = contact_lub
    return inv, log_l


@njit(cache=True, inline="always")
def pair_gap(pos, radii, i, j, width, delta, gap_cutoff, continuous, contact_lub=-1.0):
    """``(n_x, n_y, L, ln L)`` of the pair ``(i, j)``: the unit vector from ``i`` to ``j``
    (minimum image over the box width) and :func:`gap_functions` at its reduced gap; all zero
    beyond the cut-off (the pair does not act)."""
    rx = pos[j, 0] - pos[i, 0]
    rx -= width * np.rint(rx / width)
    ry = pos[j, 1] - pos[i, 1]
    r = math.sqrt(rx * rx + ry * ry)
    xi = 2.0 * r / (radii[i] + radii[j]) - 2.0
    lub, log_lub = gap_functions(xi, delta, gap_cutoff, continuous, contact_lub)
    if lub == 0.0 and log_lub == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    return rx / r, ry / r, lub, log_lub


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
    contact_lub: float = FROZEN_CONTACT,
) -> np.ndarray:
    """The 6x6 lubrication resistance of a pair with centre offset ``(dx, dy) = x_j - x_i``.

    Engine units; see the module docstring for the functions. Returns zeros beyond the cut-off.
    """
    r = math.hypot(dx, dy)
    xi = 2.0 * r / (ai + aj) - 2.0
    lub, log_lub = gap_functions(xi, delta, gap_cutoff, continuous, contact_lub)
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
    contact_lub: float = FROZEN_CONTACT,
) -> np.ndarray:
    """``R_FE : E_inf`` of a pair, ``(F_ix, F_iy, T_i, F_jx, F_jy, T_j)`` (engine units).

    ``strain_rate = (E_xx, E_xy, E_yy)``; the default is the simple shear ``u_inf = (y, 0)``.
    """
    r = math.hypot(dx, dy)
    xi = 2.0 * r / (ai + aj) - 2.0
    lub, log_lub = gap_functions(xi, delta, gap_cutoff, continuous, contact_lub)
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
    contact_lub: float = FROZEN_CONTACT,
):
    """Normal dashpot coefficient of a contact: the squeeze resistance in contact.

    ``12 pi a_i^2 a_j^2 / (a_i + a_j)^3 * L`` in ``eta_f a`` (numpy-vectorised), with ``L`` the
    squeeze function frozen at zero gap (``contact_lub < 0``, the default) or ``contact_lub``
    (:func:`contact_squeeze_function`: ``a k_n t_r`` for equal radii ``a``). Two disks with
    drags ``d_i, d_j`` and a normal spring ``k_n`` then relax their overlap on the time
    ``(d_i d_j / (d_i + d_j) + contact_dashpot) / k_n`` instead of ``d_i d_j / ((d_i + d_j) k_n)``
    with drag only (with the frozen lubrication about 500 times longer for equal disks at
    ``delta = 1e-3``): the contact limit of the time step is that much looser with lubrication.
    """
    ai = np.asarray(ai, dtype=float)
    aj = np.asarray(aj, dtype=float)
    if contact_lub >= 0.0:
        lub0 = float(contact_lub)
    else:
        lub0 = 1.0 / delta - (1.0 / (gap_cutoff + delta) if continuous else 0.0)
    return 12.0 * np.pi * ai**2 * aj**2 / (ai + aj) ** 3 * lub0


@njit(cache=True)
def stresslet_coefficients(ai, aj, lub, log_lub):
    """Dimensional leading-order stresslet coefficients of a pair (engine units).

    Jeffrey (1992) leading terms (module docstring) times ``4 pi a^2`` (G), ``8 pi a^3`` (H)
    and ``20 pi a^3 / 3`` (M), written in ``(a_i, a_j)`` so that swapping the spheres swaps the
    outputs bit for bit.

    Parameters
    ----------
    ai, aj : float
        Radii of spheres i and j (units of ``a``).
    lub, log_lub : float
        The gap functions ``L`` and ``ln L`` from :func:`gap_functions`.

    Returns
    -------
    xg_i, xg_j, yg_i, yg_j : float
        Stresslet on i (on j) per relative velocity ``(U'_i - U'_j)``, normal (``X^G``,
        ``4 pi a^2 X^G_11``) and tangential (``Y^G``), in ``eta_f a^2``.
    yh_ii, yh_ij, yh_ji, yh_jj : float
        Stresslet on the first index per rotation ``Omega'`` of the second (``8 pi a^3 Y^H``),
        in ``eta_f a^3``.
    xm_i, xm_j, ym_i, ym_j : float
        Stresslet on i (on j) per rate of strain: ``(3/2) (20 pi/3) a^3 (X^M_11 + X^M_12)`` of
        ``(n.E.n) n n`` and ``(20 pi/3) a^3 (Y^M_11 + Y^M_12)`` of ``(t.E.n) (n t + t n)``, in
        ``eta_f a^3``.
    """
    s = ai + aj
    s2 = s * s
    s3 = s2 * s
    pi = math.pi
    p = ai * aj
    # G: 4 pi a_i^2 X^G_11 = 4 pi a_i^2 * 3 lam^2 / (1+lam)^3 L
    xg_i = 12.0 * pi * ai * p * p / s3 * lub
    xg_j = 12.0 * pi * aj * p * p / s3 * lub
    # 4 pi a_i^2 Y^G_11 = 4 pi a_i^2 * lam (4 - lam + 7 lam^2) / (10 (1+lam)^3) ln L
    yg_i = 0.4 * pi * ai * p * (4.0 * ai * ai - p + 7.0 * aj * aj) / s3 * log_lub
    yg_j = 0.4 * pi * aj * p * (4.0 * aj * aj - p + 7.0 * ai * ai) / s3 * log_lub
    # H: 8 pi a_i^3 Y^H_11 = 8 pi a_i^3 lam (2 - lam) / (10 (1+lam)^2) ln L,
    #    8 pi a_i^3 Y^H_12 = 8 pi a_i^3 lam^2 (1 + 7 lam) / (20 (1+lam)^2) ln L
    yh_ii = 0.8 * pi * ai * ai * p * (2.0 * ai - aj) / s2 * log_lub
    yh_jj = 0.8 * pi * aj * aj * p * (2.0 * aj - ai) / s2 * log_lub
    yh_ij = 0.4 * pi * p * p * (ai + 7.0 * aj) / s2 * log_lub
    yh_ji = 0.4 * pi * p * p * (aj + 7.0 * ai) / s2 * log_lub
    # M: (20 pi / 3) a_i^3 X^M_11 = 8 pi a_i^4 a_j^2 / s^3 L,
    #    (20 pi / 3) a_i^3 X^M_12 = 8 pi a_i^3 a_j^3 / s^3 L (symmetric: X^M_12 = X^M_21)
    xm12 = 8.0 * pi * p * p * p / s3
    xm_i = 1.5 * (8.0 * pi * ai * ai * p * p / s3 + xm12) * lub
    xm_j = 1.5 * (8.0 * pi * aj * aj * p * p / s3 + xm12) * lub
    # (20 pi / 3) a_i^3 Y^M_11 = 1.6 pi a_i^3 a_j (a_i^2 - a_i a_j + 4 a_j^2) / s^3 ln L,
    # (20 pi / 3) a_i^3 Y^M_12 = 0.4 pi a_i^2 a_j^2 (7 a_i^2 - 10 a_i a_j + 7 a_j^2) / s^3 ln L
    ym12 = 0.4 * pi * p * p * (7.0 * (ai * ai + aj * aj) - 10.0 * p) / s3
    ym_i = (1.6 * pi * ai * ai * p * (ai * ai - p + 4.0 * aj * aj) / s3 + ym12) * log_lub
    ym_j = (1.6 * pi * aj * aj * p * (aj * aj - p + 4.0 * ai * ai) / s3 + ym12) * log_lub
    return xg_i, xg_j, yg_i, yg_j, yh_ii, yh_ij, yh_ji, yh_jj, xm_i, xm_j, ym_i, ym_j


@njit(cache=True)
def pair_stresslets(ai, aj, nx, ny, vi, vj, exx, exy, eyy, lub, log_lub, out):
    """Write the stresslets of a pair on i and on j, ``(S_xx, S_xy, S_yy)`` each, into ``out``.

    ``vi, vj``: ``(U'_x, U'_y, Omega'_z)`` of each sphere (velocities relative to the imposed
    flow at its centre, ``gammadot a`` and ``gammadot``); ``n = (nx, ny)`` from i to j;
    ``(exx, exy, eyy)`` the rate of strain (``gammadot``). ``S = -R_SU U' + R_SE : E_inf`` in
    ``eta_f gammadot a^3`` (a 3-D stresslet; the monolayer's in-plane part, ``S_zz = 0``), with
    the sign of a stress: a pair squeezed together (``du.n > 0``) has ``S_yy < 0`` for a vertical
    ``n``, a compressive particle stress.
    """
    xg_i, xg_j, yg_i, yg_j, yh_ii, yh_ij, yh_ji, yh_jj, xm_i, xm_j, ym_i, ym_j = (
        stresslet_coefficients(ai, aj, lub, log_lub)
    )
    tx = -ny
    ty = nx
    dux = vi[0] - vj[0]
    duy = vi[1] - vj[1]
    du_n = dux * nx + duy * ny
    du_t = dux * tx + duy * ty
    enx = exx * nx + exy * ny
    eny = exy * nx + eyy * ny
    e = nx * enx + ny * eny
    s_e = tx * enx + ty * eny
    wi = vi[2]
    wj = vj[2]
    # n n and (n t + t n) in (xx, xy, yy)
    nn_xx = nx * nx
    nn_xy = nx * ny
    nn_yy = ny * ny
    nt_xx = 2.0 * nx * tx
    nt_xy = nx * ty + tx * ny
    nt_yy = 2.0 * ny * ty
    cn_i = -xg_i * du_n + xm_i * e
    cn_j = -xg_j * du_n + xm_j * e
    # own rotation first in both: swapping i and j gives the same operations in the same order
    ct_i = -yg_i * du_t + ym_i * s_e - (yh_ii * wi + yh_ij * wj)
    ct_j = -yg_j * du_t + ym_j * s_e - (yh_jj * wj + yh_ji * wi)
    out[0] = cn_i * nn_xx + ct_i * nt_xx
    out[1] = cn_i * nn_xy + ct_i * nt_xy
    out[2] = cn_i * nn_yy + ct_i * nt_yy
    out[3] = cn_j * nn_xx + ct_j * nt_xx
    out[4] = cn_j * nn_xy + ct_j * nt_xy
    out[5] = cn_j * nn_yy + ct_j * nt_yy


@njit(cache=True)
def lubrication_stresslets(
    pos, radii, pairs, width, vel, n_mobile, exx, exy, eyy, delta, gap_cutoff, continuous, out,
    contact_lub=-1.0,
):  # fmt: skip
    """Hydrodynamic stresslets of every pair on its two spheres, ``out (m, 6)``.

    Parameters (engine units)
    -------------------------
    pos (n, 2), radii (n,): every disk, walls included; pairs (m, 2), minimum image in x over
    the box width ``width``.
    vel (n, 3): every disk's ``(U'_x, U'_y, Omega'_z)`` relative to the imposed flow at its
    centre (for wall disks, their imposed motion minus the flow).
    n_mobile: disks ``>= n_mobile`` are wall disks; wall-wall pairs carry nothing (as the
    forces, :func:`granflow.particles.assembly.lubrication_pair_forces`).
    exx, exy, eyy: the imposed rate of strain (simple shear ``u = (gammadot y, 0)``:
    ``exy = gammadot / 2``).
    delta, gap_cutoff, continuous, contact_lub: as the forces (:func:`gap_functions`).

    ``out[p] = (S^i_xx, S^i_xy, S^i_yy, S^j_xx, S^j_xy, S^j_yy)`` (:func:`pair_stresslets`);
    pairs beyond the cut-off get zeros. The particle stress of the lubrication is
    ``sum_p (S^i + S^j) / (l_x H)``.
    """
    buf = np.empty(6)
    for p in range(pairs.shape[0]):
        for k in range(6):
            out[p, k] = 0.0
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i >= n_mobile and j >= n_mobile:
            continue
        ai = radii[i]
        aj = radii[j]
        nx, ny, lub, log_lub = pair_gap(
            pos, radii, i, j, width, delta, gap_cutoff, continuous, contact_lub
        )
        if lub == 0.0 and log_lub == 0.0:
            continue
        pair_stresslets(ai, aj, nx, ny, vel[i], vel[j], exx, exy, eyy, lub, log_lub, buf)
        for k in range(6):
            out[p, k] = buf[k]


def pair_stresslet(
    ai: float,
    aj: float,
    dx: float,
    dy: float,
    vel_i=(0.0, 0.0, 0.0),
    vel_j=(0.0, 0.0, 0.0),
    strain_rate: tuple[float, float, float] = (0.0, 0.5, 0.0),
    *,
    delta: float = DELTA,
    gap_cutoff: float = GAP_CUTOFF,
    continuous: bool = True,
    contact_lub: float = FROZEN_CONTACT,
) -> np.ndarray:
    """Stresslets ``(S^i_xx, S^i_xy, S^i_yy, S^j_xx, S^j_xy, S^j_yy)`` of a pair (engine units).

    ``(dx, dy) = x_j - x_i``; ``vel_i, vel_j`` the non-affine ``(U'_x, U'_y, Omega'_z)``;
    ``strain_rate = (E_xx, E_xy, E_yy)``, by default the simple shear ``u_inf = (y, 0)``.
    """
    r = math.hypot(dx, dy)
    xi = 2.0 * r / (ai + aj) - 2.0
    lub, log_lub = gap_functions(xi, delta, gap_cutoff, continuous, contact_lub)
    out = np.zeros(6)
    if lub == 0.0 and log_lub == 0.0:
        return out
    vi = np.asarray(vel_i, dtype=float)
    vj = np.asarray(vel_j, dtype=float)
    pair_stresslets(ai, aj, dx / r, dy / r, vi, vj, *map(float, strain_rate), lub, log_lub, out)
    return out
