"""Closed forms of the Darcy–Reynolds model at strain 0+ (verified; corrected where the paper errs).

Everything is in engine units (:mod:`granflow.units`): lengths in ``a``, stresses in
``eta_f gammadot`` (times ``a`` in 2D), so ``J = 1/P`` and the imposed pressure is ``P_ext =
1/J_f`` after the step. Just after a step of ``J_ext`` from ``J_i`` to ``J_f`` the area fraction
is still uniform, ``phi = phi_i``, and the Darcy–Reynolds pressure solves the elliptic problem
(paper eq. ``PP_ODE``, constant ``R``)::

    d_y (R^-1 d_y P) + (phi_i - phi_SS(1/P)) / gamma0 = 0,      0 < y < H,
    d_y P(0) = 0,      P(H) + kappa / (phi_i R) d_y P(H) = 1 / J_f,

with ``phi_SS(J) = phi_c - K J^beta``. This module gives its closed forms:

- small steps (linearised problem, any ``beta``): :func:`nonlocal_length`,
  :func:`linear_initial_profile`, :func:`linear_bottom_pressure_ratio`,
  :func:`linear_rescaled_bottom_pressure`;
- a jammed start (``J_i = 0``, ``phi_i = phi_c``, ``beta = 1/2``): :func:`jammed_profile`,
  :func:`jammed_depth`, :func:`jammed_bottom_pressure`, :func:`jammed_bottom_pressure_large_H`;
- a flowing start with ``beta = 1/2`` and any step size: :func:`flowing_depth_beta_half`,
  :func:`flowing_profile_beta_half`, :func:`flowing_bottom_pressure_beta_half`;
- helpers: :func:`rescaled_bottom_pressure`, :func:`steady_state_bottom_pressure_ratio`,
  :func:`diffusivity`, :func:`from_scene`.

Every formula here is tested against an independent numerical solution of the elliptic problem
(``tests/continuum/test_analytic.py``). This module depends on numpy and scipy only (and on
:mod:`granflow.errors` for its error class); it never imports the solver.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq

from granflow.errors import GranflowError

__all__ = [
    "AnalyticDomainError",
    "SceneNumbers",
    "diffusivity",
    "flowing_bottom_pressure_beta_half",
    "flowing_depth_beta_half",
    "flowing_profile_beta_half",
    "from_scene",
    "jammed_bottom_pressure",
    "jammed_bottom_pressure_large_H",
    "jammed_depth",
    "jammed_profile",
    "linear_bottom_pressure_ratio",
    "linear_initial_profile",
    "linear_rescaled_bottom_pressure",
    "nonlocal_length",
    "rescaled_bottom_pressure",
    "steady_state_bottom_pressure_ratio",
]


FloatOrArray = float | np.ndarray  # a float for scalar input, an array otherwise


class AnalyticDomainError(GranflowError, ValueError):
    """Parameters outside the domain where a closed form exists (one line says which)."""


# ----------------------------------------------------------------------------- helpers


def _check_positive(name: str, value) -> None:
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v) & (v > 0)):
        raise AnalyticDomainError(f"{name}: expected finite values > 0, got {value!r}")


def _check_non_negative(name: str, value) -> None:
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v) & (v >= 0)):
        raise AnalyticDomainError(f"{name}: expected finite values >= 0, got {value!r}")


def _scalar_or_array(out: np.ndarray):
    return float(out) if out.ndim == 0 else out


def _broadcast_loop(func, *args):
    """Apply a scalar ``func`` over the broadcast of ``args``; float for scalar input."""
    arrays = np.broadcast_arrays(*[np.asarray(a, dtype=float) for a in args])
    out = np.empty(arrays[0].shape)
    for idx in np.ndindex(out.shape):
        out[idx] = func(*(float(a[idx]) for a in arrays))
    return _scalar_or_array(out)


def _inverse_Dn(x, k):
    """``1/Dn = 1/(cosh x + k sinh x)`` without overflow for large ``x >= 0``."""
    x = np.asarray(x, dtype=float)
    k = np.asarray(k, dtype=float)
    e = np.exp(-2.0 * x)
    return 2.0 * np.exp(-x) / ((1.0 + k) + (1.0 - k) * e)


# ----------------------------------------------------------------------------- linear theory


def nonlocal_length(
    J_i: ArrayLike, gamma0: ArrayLike, K: ArrayLike, beta: ArrayLike, R: ArrayLike
) -> FloatOrArray:
    """Non-local length of the Darcy–Reynolds model, paper eq. (``l``).

    ``ell = sqrt(gamma0 / (K beta R J_i^(beta+1)))`` (the paper's formula is right; it equals
    ``sqrt(-gamma0 / (R J_i^2 phi_SS'(J_i)))`` for ``phi_SS = phi_c - K J^beta``).

    Parameters
    ----------
    J_i : float or array
        Viscous number of the initial steady state (> 0; ``ell -> inf`` as ``J_i -> 0``).
    gamma0 : float or array
        Darcy–Reynolds relaxation strain.
    K, beta : float or array
        Steady law ``phi_SS(J) = phi_c - K J^beta``.
    R : float or array
        Drag resistance ``R(phi_i)`` (dimensionless; ``R/a`` in 2D, 6 for the paper).

    Returns
    -------
    float or ndarray
        ``ell / a``.

    Examples
    --------
    The paper's dilation scene (``J_i = 1.6e-3``, ``H = 33 a``) has ``H/ell`` about 0.61:

    >>> ell = nonlocal_length(1.6e-3, gamma0=0.48, K=0.67, beta=0.44, R=6.0)
    >>> round(ell, 2), round(33 / ell, 3)
    (53.68, 0.615)
    """
    J_i = np.asarray(J_i, dtype=float)
    _check_positive("J_i", J_i)
    return _scalar_or_array(np.sqrt(gamma0 / (K * beta * R * np.power(J_i, beta + 1.0))))


def _kappa_term(kappa, phi_i, R, ell):
    return np.asarray(kappa, dtype=float) / (
        np.asarray(phi_i, dtype=float) * np.asarray(R, dtype=float) * np.asarray(ell, dtype=float)
    )


def linear_initial_profile(
    y: ArrayLike, J_i: float, J_f: float, H: float, ell: float, kappa: float, phi_i: float, R: float
) -> FloatOrArray:
    """Pressure profile at strain 0+ after a small step, paper eq. (``initial_stress_profile``).

    ``P(y) = 1/J_i - (1/J_i - 1/J_f) cosh(y/ell) / Dn`` with
    ``Dn = cosh(H/ell) + kappa/(phi_i R ell) sinh(H/ell)``.

    It solves the linearised elliptic problem ``dP'' - dP/ell^2 = 0`` for
    ``dP = P - 1/J_i``. The paper prints this equation (``PP_ODE_lin``) with a ``+`` sign, whose
    solutions would be ``cos(y/ell)``; the sign is ``-`` (``phi_SS(1/P)`` increases with ``P``)
    and the paper's profile, with ``cosh``, is the right one. An oracle for small steps only:
    its error relative to the nonlinear problem is of order ``|J_f - J_i| / J_i``.

    Parameters
    ----------
    y : float or array
        Height above the bottom wall, ``0 <= y <= H`` (units of ``a``).
    J_i, J_f : float
        Viscous numbers before and after the step (> 0).
    H : float
        Layer height ``H_i / a`` at the step.
    ell : float
        Non-local length (:func:`nonlocal_length`).
    kappa : float
        Top-wall hydraulic resistance over ``eta_f`` (>= 0).
    phi_i, R : float
        Initial area fraction and drag resistance ``R(phi_i)``.

    Returns
    -------
    float or ndarray
        ``P(y)`` in units of ``eta_f gammadot`` (times ``a`` in 2D).
    """
    _check_positive("J_i", J_i)
    _check_positive("J_f", J_f)
    _check_positive("ell", ell)
    _check_non_negative("kappa", kappa)
    y = np.asarray(y, dtype=float)
    x = np.asarray(H, dtype=float) / ell
    k = _kappa_term(kappa, phi_i, R, ell)
    # cosh(y/ell)/Dn = (e^{(y-H)/ell} + e^{-(y+H)/ell}) / ((1+k) + (1-k) e^{-2H/ell})
    ratio = (np.exp((y - H) / ell) + np.exp(-(y + H) / ell)) / (
        (1.0 + k) + (1.0 - k) * np.exp(-2.0 * x)
    )
    return _scalar_or_array(1.0 / J_i - (1.0 / J_i - 1.0 / J_f) * ratio)


def linear_bottom_pressure_ratio(
    J_i: ArrayLike,
    J_f: ArrayLike,
    H: ArrayLike,
    ell: ArrayLike,
    kappa: ArrayLike,
    phi_i: ArrayLike,
    R: ArrayLike,
) -> FloatOrArray:
    """Bottom pressure over the imposed pressure at strain 0+, small steps, paper eq. (``Pbtr``).

    ``P(0)/P_ext = J_f/J_i - (J_f/J_i - 1) / Dn``, ``Dn = cosh(H/ell) + kappa/(phi_i R ell)
    sinh(H/ell)``, with ``P_ext = 1/J_f``.

    The paper prints ``+ (J_f/J_i - 1)/Dn``, which is wrong: at ``H/ell -> 0`` the whole
    layer feels the step at once, so ``P(0) -> P_ext`` (ratio 1), not ``2 J_f/J_i - 1``.
    Same parameters as :func:`linear_initial_profile`. An oracle for small steps only.
    """
    _check_positive("J_i", J_i)
    _check_positive("J_f", J_f)
    _check_positive("ell", ell)
    q = np.asarray(J_f, dtype=float) / np.asarray(J_i, dtype=float)
    inv = _inverse_Dn(np.asarray(H, dtype=float) / ell, _kappa_term(kappa, phi_i, R, ell))
    return _scalar_or_array(q - (q - 1.0) * inv)


def rescaled_bottom_pressure(
    P0_over_Pext: ArrayLike, J_i: ArrayLike, J_f: ArrayLike
) -> FloatOrArray:
    """Rescaled bottom pressure ``DeltaP = (P(0)/P_ext - 1) / (J_f/J_i - 1)``.

    0 when the bottom pressure already equals the new imposed pressure (the whole layer felt
    the step), 1 when it is still the initial pressure ``1/J_i`` (the steady-state model's
    prediction at strain 0+). In ``[0, 1]`` for any solution of the elliptic problem, dilation
    or compaction. The paper's printed definition is not bounded; this is the corrected one.

    Parameters
    ----------
    P0_over_Pext : float or array
        ``P(0) J_f``.
    J_i, J_f : float or array
        Viscous numbers before and after the step (> 0, different).
    """
    _check_positive("J_i", J_i)
    _check_positive("J_f", J_f)
    q = np.asarray(J_f, dtype=float) / np.asarray(J_i, dtype=float)
    if np.any(q == 1.0):
        raise AnalyticDomainError("rescaled_bottom_pressure: expected J_f != J_i, got J_f == J_i")
    return _scalar_or_array((np.asarray(P0_over_Pext, dtype=float) - 1.0) / (q - 1.0))


def linear_rescaled_bottom_pressure(
    H_over_ell: ArrayLike, kappa_term: ArrayLike = 0.0
) -> FloatOrArray:
    """Linear theory of :func:`rescaled_bottom_pressure`: ``DeltaP = 1 - 1/Dn``.

    ``Dn = cosh(H/ell) + kappa_term sinh(H/ell)``, ``kappa_term = kappa/(phi_i R ell)``.
    Goes from 0 (``H/ell -> 0``) to 1 (``H/ell -> inf``); the collapse variable of the paper's
    ``DeltaP`` against ``H/ell`` figure.

    Parameters
    ----------
    H_over_ell : float or array
        ``H_i / ell`` (>= 0).
    kappa_term : float or array
        ``kappa / (phi_i R ell)`` (>= 0).

    Examples
    --------
    >>> [round(linear_rescaled_bottom_pressure(x), 4) for x in (0.0, 1.0, 40.0)]
    [0.0, 0.3519, 1.0]
    """
    _check_non_negative("H_over_ell", H_over_ell)
    _check_non_negative("kappa_term", kappa_term)
    x = np.asarray(H_over_ell, dtype=float)
    k = np.asarray(kappa_term, dtype=float)
    inv = _inverse_Dn(x, k)
    # (Dn - 1)/Dn with Dn - 1 = 2 sinh^2(x/2) + k sinh x: no cancellation for small x
    small = x < 20.0
    xs = np.where(small, x, 0.0)
    dm1 = 2.0 * np.sinh(0.5 * xs) ** 2 + k * np.sinh(xs)
    out = np.where(small, dm1 * inv, 1.0 - inv)
    return _scalar_or_array(np.clip(out, 0.0, 1.0))


def steady_state_bottom_pressure_ratio(J_i: ArrayLike, J_f: ArrayLike) -> FloatOrArray:
    """``P(0)/P_ext = J_f/J_i`` at strain 0+ in the steady-state model.

    With ``phi = phi_SS(1/P)`` the pressure cannot change in the bulk at strain 0+, so the
    bottom keeps ``1/J_i`` while the top wall carries ``1/J_f``.
    """
    _check_positive("J_i", J_i)
    _check_positive("J_f", J_f)
    return _scalar_or_array(np.asarray(J_f, dtype=float) / np.asarray(J_i, dtype=float))


def diffusivity(phi: ArrayLike, K: float, beta: float, R: float, phi_c: float) -> FloatOrArray:
    """Diffusivity of the steady-state model, paper eq. (``SS_PDE``).

    ``D(phi) = K^(1/beta) / (R beta (phi_c - phi)^(1 + 1/beta)) = 1/(R beta K J^(1+beta))``
    at ``J = J_SS(phi)``. Linked to the non-local length by ``ell^2 / D = gamma0`` (the paper
    writes ``D/ell^2 = gamma0``, which is inverted). Undefined at and above ``phi_c``.

    Parameters
    ----------
    phi : float or array
        Area fraction (< ``phi_c``).
    K, beta, phi_c : float
        Steady law ``phi_SS(J) = phi_c - K J^beta``.
    R : float
        Drag resistance.

    Returns
    -------
    float or ndarray
        ``D`` in units of ``a^2 gammadot``.
    """
    gap = phi_c - np.asarray(phi, dtype=float)
    if np.any(gap <= 0):
        raise AnalyticDomainError(
            f"diffusivity: expected phi < phi_c = {phi_c}, got phi = {np.max(phi)!r}"
        )
    return _scalar_or_array(K ** (1.0 / beta) / (R * beta * np.power(gap, 1.0 + 1.0 / beta)))


# ----------------------------------------------------------------------------- jammed start


def _jammed_A(A):
    _check_positive("A", A)
    return float(A)


def jammed_profile(y: ArrayLike, r0: float, A: float) -> FloatOrArray:
    """Pressure profile at strain 0+ after a step from a jammed state (paper appendix B.1).

    ``J_i = 0``, ``phi_i = phi_c``, ``beta = 1/2``: the problem is ``P'' = -A / sqrt(P)`` with
    ``A = R K / gamma0``. With ``r = sqrt(P)`` and ``r0 = r(0)``::

        P(y) = r0^2 (2 cos(theta/3) - 1)^2,    cos(theta) = 1 - 9 A y^2 / (8 r0^3),

    the positive root of the cubic ``(r0 - r)(2 r0 + r)^2 = 9 A y^2 / 4`` (equivalently
    ``y(r) = (2/(3 sqrt A)) sqrt(r0 - r) (2 r0 + r)``, :func:`jammed_depth`). The paper's
    cubic ``Q(r)`` (its eq. after ``first_order_intermediate``) lacks a factor ``A^2`` on its
    ``y^2`` term, and so does the argument of its ``varphi`` in eq. ``stress_profile_phic``
    (its ``P(0)`` is right); its bottom curvature ``-2/C`` should read ``-2 A^2/C = -A/r0``.
    Evaluated as ``r = r0 (1 - 4 sin^2(theta/6))``, ``sin(theta/2) = sqrt(9 A y^2/(16 r0^3))``,
    which keeps full precision near the bottom.

    Parameters
    ----------
    y : float or array
        Height above the bottom wall, ``0 <= y <= y_max = (4/3) r0^(3/2) / sqrt(A)`` (where
        ``P`` reaches 0).
    r0 : float
        ``sqrt(P(0))``.
    A : float
        ``R(phi_c) K / gamma0``.

    Returns
    -------
    float or ndarray
        ``P(y)``.
    """
    A = _jammed_A(A)
    _check_positive("r0", r0)
    y = np.asarray(y, dtype=float)
    s2 = 9.0 * A * y * y / (16.0 * r0**3)  # sin^2(theta/2)
    if np.any(s2 > 1.0 + 1e-12) or np.any(y < 0):
        raise AnalyticDomainError(
            f"jammed_profile: expected 0 <= y <= {4.0 / 3.0 * r0**1.5 / math.sqrt(A)!r} "
            f"(P reaches 0 there), got y up to {np.max(y)!r}"
        )
    theta = 2.0 * np.arcsin(np.sqrt(np.minimum(s2, 1.0)))
    r = r0 * (1.0 - 4.0 * np.sin(theta / 6.0) ** 2)
    return _scalar_or_array(r * r)


def jammed_depth(P: ArrayLike, r0: float, A: float) -> FloatOrArray:
    """Inverse of :func:`jammed_profile`: ``y(P) = (2/(3 sqrt A)) sqrt(r0 - r) (2 r0 + r)``.

    ``r = sqrt(P)``, ``0 <= r <= r0``; from the first integral ``(P')^2 = 4 A (r0 - r)``.
    """
    A = _jammed_A(A)
    r = np.sqrt(np.asarray(P, dtype=float))
    if np.any(r > r0 * (1 + 1e-14)):
        raise AnalyticDomainError(f"jammed_depth: expected P <= P(0) = {r0 * r0!r}")
    return _scalar_or_array(
        2.0 / (3.0 * math.sqrt(A)) * np.sqrt(np.maximum(r0 - r, 0.0)) * (2.0 * r0 + r)
    )


def jammed_bottom_pressure(
    H: ArrayLike, J_f: ArrayLike, A: float, kappa: float = 0.0, phi_c: float = 0.80, R: float = 6.0
) -> FloatOrArray:
    """Bottom pressure ``P(0)`` at strain 0+ after a step from a jammed state (``beta = 1/2``).

    The top condition ``P(H) + kappa/(phi_c R) P'(H) = 1/J_f`` fixes ``r0 = sqrt(P(0))``.
    With the first integral ``P'(y) = -2 sqrt(A (r0 - r))`` (dilation) it reads, with
    ``w = r0 - r_H``::

        r_H^2 - 2 kappa sqrt(A w) / (phi_c R) = 1/J_f,     w (3 r_H + 2 w)^2 = 9 A H^2 / 4,

    the second being the profile's cubic at ``y = H``. For ``kappa = 0``, ``r_H = J_f^(-1/2)``
    and ``(r0 - r_H)(2 r0 + r_H)^2 = 9 A H^2/4``. ``r_H`` is explicit in ``w`` and the cubic's
    left side increases with ``w``; ``w`` is found by ``brentq`` in ``[0, (9 A H^2/16)^(1/3)]``.
    No closed form exists (paper: "must be done numerically").

    Parameters
    ----------
    H : float or array
        Layer height ``H_i / a`` (>= 0).
    J_f : float or array
        Viscous number after the step (> 0); ``P_ext = 1/J_f``.
    A : float
        ``R(phi_c) K / gamma0``.
    kappa : float
        Top-wall hydraulic resistance over ``eta_f`` (>= 0).
    phi_c, R : float
        Only used with ``kappa > 0``.

    Returns
    -------
    float or ndarray
        ``P(0)`` (divide by ``1/J_f`` for ``P(0)/P_ext``).

    Examples
    --------
    The ``H^(4/3)`` law is reached slowly (``A = 6 * 0.67 / 0.48``):

    >>> A = 6 * 0.67 / 0.48
    >>> [round(jammed_bottom_pressure(H, 1e-2, A) / jammed_bottom_pressure_large_H(H, A), 3)
    ...  for H in (10.0, 100.0, 1000.0)]
    [2.258, 1.042, 1.002]
    """
    A = _jammed_A(A)
    _check_non_negative("H", H)
    _check_positive("J_f", J_f)
    _check_non_negative("kappa", kappa)
    k2 = 2.0 * kappa * math.sqrt(A) / (phi_c * R)

    def one(H, J_f):
        if H == 0.0:
            return 1.0 / J_f
        target = 9.0 * A * H * H / 4.0

        def r_top(w):
            return math.sqrt(1.0 / J_f + k2 * math.sqrt(w))

        def g(w):
            return w * (3.0 * r_top(w) + 2.0 * w) ** 2 - target

        w_hi = (target / 4.0) ** (1.0 / 3.0)
        w = brentq(g, 0.0, w_hi, xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=400)
        return (r_top(w) + w) ** 2

    return _broadcast_loop(one, H, J_f)


def jammed_bottom_pressure_large_H(H: ArrayLike, A: float) -> FloatOrArray:
    """Large-``H`` limit of :func:`jammed_bottom_pressure`: ``P(0) -> (9 A H^2/16)^(2/3)``.

    The ``H^(4/3)`` law of the paper's appendix B.1 (its ``P(0) = gamma0^2 C^2/(4 R^2 K^2)``
    with ``C ~ H^(2/3)``); independent of ``J_f`` and ``kappa`` at leading order.
    """
    A = _jammed_A(A)
    H = np.asarray(H, dtype=float)
    return _scalar_or_array(np.power(9.0 * A * H * H / 16.0, 2.0 / 3.0))


# ----------------------------------------------------------------------------- flowing start
#
# beta = 1/2, phi_i = phi_SS(J_i): P'' = -A (P^-1/2 - s), A = R K/gamma0, s = sqrt(J_i).
# First integral (paper's, correct): (P')^2 = 2A (r0 - r)(2 - s (r + r0)), r = sqrt(P).
# With u = |r - r0|, sigma = -1 (dilation, r = r0 - u) or +1 (compaction, r = r0 + u) and
# c = 2 |1 - s r0|, it is (P')^2 = 2 A u (c + s u) and, since dP = 2 r dr and
# r0 - sigma c/(2 s) = 1/s in both cases,
#     y = sqrt(2/A)/s [ (2/sqrt s) asinh(sqrt(s u / c)) + sigma sqrt(u (c + s u)) ].


def _flowing_y(u, c, s, A, sigma):
    u = np.asarray(u, dtype=float)
    with np.errstate(divide="ignore"):
        x = np.where(u > 0, np.sqrt(s * u / c), 0.0)
    return (
        math.sqrt(2.0 / A)
        / s
        * (2.0 / math.sqrt(s) * np.arcsinh(x) + sigma * np.sqrt(u * (c + s * u)))
    )


def _flowing_state(P0, J_i, A):
    _check_positive("P0", P0)
    _check_positive("J_i", J_i)
    _check_positive("A", A)
    s = math.sqrt(J_i)
    r0 = math.sqrt(P0)
    if s * r0 == 1.0:
        raise AnalyticDomainError(
            "flowing beta=1/2 profile: expected P0 != 1/J_i (no step), got P0 == 1/J_i"
        )
    sigma = -1.0 if s * r0 < 1.0 else 1.0
    return s, r0, sigma, 2.0 * abs(1.0 - s * r0)


def flowing_depth_beta_half(P: ArrayLike, P0: float, J_i: float, A: float) -> FloatOrArray:
    """Height ``y(P)`` of the strain-0+ profile after a step from a flowing state, ``beta = 1/2``.

    Corrected form of the paper's eq. (``stress_solution_flat_profile``), appendix B.2. With
    ``phi_i = phi_SS(J_i)`` the problem is ``P'' = -A (P^(-1/2) - J_i^(1/2))``,
    ``A = R(phi_i) K / gamma0``; the paper's first integral (its eq. before
    ``stress_ode_flat_profile``) is right::

        (1/2) (P')^2 = A [2 (sqrt(P0) - sqrt(P)) + sqrt(J_i) (P - P0)] = A g(P)^2,

    and separating variables gives, upper signs for a dilation (``J_f > J_i``, ``P <= P0 <
    1/J_i``, ``P' <= 0``), lower signs for a compaction (``1/J_i < P0 <= P``, ``P' >= 0``)::

        y = sqrt(2 gamma0 / (R K J_i)) * { -+ g(P)
            + J_i^(-1/4) ln[ (-+ J_i^(1/4) g(P) + sqrt(P J_i) - 1) / (sqrt(P0 J_i) - 1) ] }.

    The paper prints the prefactor ``sqrt(gamma0 / (2 R K J_i))`` (a factor 2 too small) and
    ``+ g`` for both signs (the ``g`` term is ``-g`` in a dilation, ``+g`` in a compaction).
    Computed in the equivalent form, with ``u = |sqrt(P) - sqrt(P0)|``,
    ``c = 2 |1 - sqrt(J_i P0)|``, ``s = sqrt(J_i)`` and ``sigma = -1`` (dilation) or ``+1``::

        y = sqrt(2/A)/s [ (2/sqrt s) asinh(sqrt(s u / c)) + sigma sqrt(u (c + s u)) ].

    Parameters
    ----------
    P : float or array
        Pressures between ``P0`` and the top pressure (dilation: ``0 < P <= P0``).
    P0 : float
        Bottom pressure ``P(0)`` (``!= 1/J_i``).
    J_i : float
        Viscous number of the initial steady state (> 0).
    A : float
        ``R(phi_i) K / gamma0``.

    Returns
    -------
    float or ndarray
        ``y(P) / a``.
    """
    s, r0, sigma, c = _flowing_state(P0, J_i, A)
    r = np.sqrt(np.asarray(P, dtype=float))
    u = sigma * (r - r0)
    if np.any(u < -1e-14 * r0) or np.any(r <= 0):
        side = "0 < P <= P0" if sigma < 0 else "P >= P0"
        raise AnalyticDomainError(f"flowing_depth_beta_half: expected {side} (P0 = {P0!r})")
    return _scalar_or_array(_flowing_y(np.maximum(u, 0.0), c, s, A, sigma))


def flowing_profile_beta_half(y: ArrayLike, P0: float, J_i: float, A: float) -> FloatOrArray:
    """Pressure profile ``P(y)`` at strain 0+ after a step from a flowing state, ``beta = 1/2``.

    The inverse of :func:`flowing_depth_beta_half` (``y`` increases with ``|sqrt(P) -
    sqrt(P0)|``), found by vectorised bisection to round-off.

    Parameters
    ----------
    y : float or array
        Heights ``>= 0``; in a dilation at most the height where ``P`` would reach 0.
    P0, J_i, A : float
        As in :func:`flowing_depth_beta_half`.

    Returns
    -------
    float or ndarray
        ``P(y)``.
    """
    s, r0, sigma, c = _flowing_state(P0, J_i, A)
    y = np.asarray(y, dtype=float)
    if np.any(y < 0):
        raise AnalyticDomainError("flowing_profile_beta_half: expected y >= 0")
    y_top = float(np.max(y)) if y.size else 0.0
    if sigma < 0:
        u_hi = r0
        y_max = float(_flowing_y(u_hi, c, s, A, sigma))
        if y_top > y_max * (1 + 1e-12):
            raise AnalyticDomainError(
                f"flowing_profile_beta_half: expected y <= {y_max!r} (P reaches 0 there), "
                f"got y = {y_top!r}"
            )
    else:
        u_hi = max(r0, 1.0)
        while float(_flowing_y(u_hi, c, s, A, sigma)) < y_top:
            u_hi *= 2.0
    lo = np.zeros_like(y)
    hi = np.full_like(y, u_hi)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        below = _flowing_y(mid, c, s, A, sigma) < y
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    r = r0 + sigma * 0.5 * (lo + hi)
    return _scalar_or_array(r * r)


def flowing_bottom_pressure_beta_half(
    H: ArrayLike,
    J_i: ArrayLike,
    J_f: ArrayLike,
    gamma0: float,
    K: float,
    R: float,
    kappa: float = 0.0,
    phi_i: float | None = None,
) -> FloatOrArray:
    """Bottom pressure ``P(0)`` at strain 0+ after any step from a flowing state, ``beta = 1/2``.

    Solves the top condition ``P(H) + kappa/(phi_i R) P'(H) = 1/J_f`` on the corrected
    solution of :func:`flowing_depth_beta_half`, with ``P'(H) = -+ sqrt(2 A) g(P(H))``. The
    unknown is ``c = 2 |1 - sqrt(J_i P0)|`` (found by ``brentq`` on ``ln c``, so that thick
    layers, where ``P0`` is exponentially close to ``1/J_i``, keep full precision); for each
    ``c`` the top pressure follows from the top condition (explicitly for ``kappa = 0``,
    ``P(H) = 1/J_f``). The paper leaves this step implicit ("set by the top wall boundary
    condition"). Reduces to :func:`linear_bottom_pressure_ratio` (times ``1/J_f``) for small
    steps and to :func:`jammed_bottom_pressure` as ``J_i -> 0``.

    Parameters
    ----------
    H : float or array
        Layer height ``H_i / a`` (>= 0).
    J_i, J_f : float or array
        Viscous numbers before and after the step (> 0, different).
    gamma0, K : float
        Darcy–Reynolds relaxation strain and the steady law's ``K`` (``beta = 1/2``).
    R : float
        Drag resistance ``R(phi_i)``.
    kappa : float
        Top-wall hydraulic resistance over ``eta_f`` (>= 0).
    phi_i : float, optional
        Initial area fraction; needed when ``kappa > 0``.

    Returns
    -------
    float or ndarray
        ``P(0)`` (times ``J_f`` for ``P(0)/P_ext``).
    """
    _check_non_negative("H", H)
    _check_positive("J_i", J_i)
    _check_positive("J_f", J_f)
    _check_non_negative("kappa", kappa)
    if kappa > 0 and phi_i is None:
        raise AnalyticDomainError("flowing_bottom_pressure_beta_half: kappa > 0 needs phi_i")
    A = R * K / gamma0
    kt = kappa / (phi_i * R) if kappa > 0 else 0.0

    def one(H, J_i, J_f):
        if J_f == J_i:
            raise AnalyticDomainError(
                "flowing_bottom_pressure_beta_half: expected J_f != J_i, got J_f == J_i"
            )
        if H == 0.0:
            return 1.0 / J_f
        s = math.sqrt(J_i)
        r_f = 1.0 / math.sqrt(J_f)
        sigma = -1.0 if J_f > J_i else 1.0
        c_f = 2.0 * abs(1.0 - s * r_f)

        def u_top(c):
            r0 = (1.0 + sigma * 0.5 * c) / s
            u_max = abs(r_f - r0)
            if kt == 0.0 or u_max == 0.0:
                return u_max

            def top(u):
                r = r0 + sigma * u
                return r * r + sigma * kt * math.sqrt(2.0 * A * u * (c + s * u)) - 1.0 / J_f

            f0, f1 = top(0.0), top(u_max)
            if f0 * f1 >= 0.0:  # a root at an end, up to round-off (c next to c_f)
                return 0.0 if abs(f0) <= abs(f1) else u_max
            return brentq(top, 0.0, u_max, xtol=1e-300, rtol=4 * np.finfo(float).eps)

        def F(t):
            c = math.exp(t)
            return float(_flowing_y(u_top(c), c, s, A, sigma)) - H

        t_hi, t_lo = math.log(c_f), math.log(1e-300)
        if F(t_lo) < 0.0:  # so thick that P0 = 1/J_i to round-off
            return 1.0 / J_i
        t = brentq(F, t_lo, t_hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=400)
        return (1.0 + sigma * 0.5 * math.exp(t)) ** 2 / J_i

    return _broadcast_loop(one, H, J_i, J_f)


# ----------------------------------------------------------------------------- scenes


@dataclasses.dataclass(frozen=True)
class SceneNumbers:
    """The dimensionless numbers of a scene's step at strain 0+ (see :func:`from_scene`).

    Attributes
    ----------
    J_i, J_f : float
        Viscous numbers before and after the step.
    phi_i : float
        Initial (uniform) area fraction.
    K, beta, phi_c : float
        Power-law steady rheology.
    gamma0 : float
        Darcy–Reynolds relaxation strain.
    R : float
        Drag resistance ``R(phi_i)``.
    kappa : float
        Top-wall hydraulic resistance over ``eta_f``.
    H : float
        Initial layer height ``H_i / a``.
    ell : float
        Non-local length (``inf`` for a jammed start).
    """

    J_i: float
    J_f: float
    phi_i: float
    K: float
    beta: float
    phi_c: float
    gamma0: float
    R: float
    kappa: float
    H: float
    ell: float

    @property
    def H_over_ell(self) -> float:
        """``H_i / ell`` (0 for a jammed start)."""
        return self.H / self.ell

    @property
    def kappa_term(self) -> float:
        """``kappa / (phi_i R ell)``, the top wall's weight in ``Dn``."""
        return self.kappa / (self.phi_i * self.R * self.ell)

    @property
    def A(self) -> float:
        """``R K / gamma0``, the coefficient of the ``beta = 1/2`` closed forms."""
        return self.R * self.K / self.gamma0

    @property
    def steady_state_bottom_pressure_ratio(self) -> float:
        """``J_f / J_i``: the steady-state model at strain 0+ (``inf`` for a jammed start)."""
        return math.inf if self.J_i == 0 else self.J_f / self.J_i

    @property
    def linear_bottom_pressure_ratio(self) -> float:
        """``P(0)/P_ext`` of the linear theory (small steps; NaN for a jammed start)."""
        if self.J_i == 0:
            return math.nan
        return linear_bottom_pressure_ratio(
            self.J_i, self.J_f, self.H, self.ell, self.kappa, self.phi_i, self.R
        )

    @property
    def linear_rescaled_bottom_pressure(self) -> float:
        """``DeltaP = 1 - 1/Dn`` of the linear theory (NaN for a jammed start)."""
        if self.J_i == 0:
            return math.nan
        return linear_rescaled_bottom_pressure(self.H_over_ell, self.kappa_term)

    @property
    def bottom_pressure_ratio_beta_half(self) -> float:
        """Exact ``P(0)/P_ext`` for ``beta = 1/2`` at any step size (NaN for another beta).

        :func:`jammed_bottom_pressure` for a jammed start, else
        :func:`flowing_bottom_pressure_beta_half`.
        """
        if self.beta != 0.5:
            return math.nan
        if self.J_i == 0:
            P0 = jammed_bottom_pressure(self.H, self.J_f, self.A, self.kappa, self.phi_c, self.R)
        else:
            P0 = flowing_bottom_pressure_beta_half(
                self.H, self.J_i, self.J_f, self.gamma0, self.K, self.R, self.kappa, self.phi_i
            )
        return P0 * self.J_f


def from_scene(scene) -> SceneNumbers:
    """The numbers of the closed forms for a granflow scene.

    Reads ``scene.rheology`` (``K``, ``beta``, ``phi_c``: a power-law rheology),
    ``scene.closure.gamma0`` (a Darcy–Reynolds-type closure), ``scene.drag.resistance``,
    ``scene.walls.top`` (``kappa``; ``"auto"`` resolved for one touching layer of wall
    particles, ``N_wall a / l_x = 1/2``, i.e. ``3 pi``), ``scene.layer.height_over_a`` and the
    protocol's ``J_initial`` / ``J_final``.

    Raises
    ------
    AnalyticDomainError
        If the scene has no power-law rheology, no ``gamma0`` or no continuum layer.
    """
    rh = scene.rheology
    for key in ("K", "beta", "phi_c"):
        if not hasattr(rh, key):
            raise AnalyticDomainError(
                f"from_scene: expected a power-law rheology with {key}, got '{rh.name}'"
            )
    gamma0 = getattr(scene.closure, "gamma0", None)
    if gamma0 is None:
        raise AnalyticDomainError(
            f"from_scene: expected a closure with gamma0, got '{scene.closure.name}'"
        )
    if scene.layer is None:
        raise AnalyticDomainError("from_scene: expected a scene with a [layer] section")
    J_i = float(scene.protocol.J_initial)
    J_f = float(scene.protocol.J_final)
    phi_i = float(scene.phi_initial)
    R = float(np.asarray(scene.drag.resistance(phi_i)))
    top = scene.walls.top.resolve(0.5)
    kappa = float(top.kappa_value) if hasattr(top, "kappa_value") else 0.0
    K, beta = float(rh.K), float(rh.beta)
    ell = math.inf if J_i == 0 else nonlocal_length(J_i, gamma0, K, beta, R)
    return SceneNumbers(
        J_i=J_i,
        J_f=J_f,
        phi_i=phi_i,
        K=K,
        beta=beta,
        phi_c=float(rh.phi_c),
        gamma0=float(gamma0),
        R=R,
        kappa=kappa,
        H=float(scene.layer.height_over_a),
        ell=ell,
    )
