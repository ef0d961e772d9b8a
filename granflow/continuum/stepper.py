"""The variable-step BDF loop of the continuum engine, in numba, for any laws.

:func:`advance_targets` runs the whole step loop (predictor, Newton, error estimate, step and
order control, landing rule, dense output) from one landing strain to the next without leaving
numba; the records between landings are filled from the BDF interpolating polynomial of the
step that crosses them (:func:`dense_record`). The
laws enter through their compiled kernels (:mod:`granflow.laws.kernels`): the
:class:`Model` holds them as first-class function pointers of one type with their parameters
as float arrays, and :func:`law_terms` calls each once per Newton iteration over all cells.
One compiled loop (one signature, compiled and cached once) thus serves the built-in laws and
any plugin's alike; a kernel is compiled and cached in its
own module's file. A law without a kernel is called back in Python through
:attr:`Model.python` (the documented fallback; its exceptions come back as
:data:`LAW_FAILED`).

Only :func:`advance_targets` is called from Python: the functions it calls are compiled
without the Python and C wrappers of an entry point (``no_cpython_wrapper``,
``no_cfunc_wrapper``), and those with a single call site (:func:`advance`, :func:`newton`,
:func:`dense_record`) are inlined there, so that their callees are not optimised again in a
module of their own; every function is compiled for one set of argument types.

Numba code cannot read the clock: a call of :func:`advance_targets` is bounded by a budget of
step attempts, after which it returns :data:`PAUSED` with the whole state in its arguments and
results, so that the Python loop can call its hooks (and Ctrl-C can act) and resume exactly
where it stopped. A Newton iterate or converged state with a cell at or above ``phi_c`` (or a
non-finite ``1/phi`` or ``P``) is not admissible (:func:`admissible`): the step is cut like a
Newton failure.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from granflow.continuum.kernels import (
    assemble_step_p,
    block_thomas_work,
    flux_divergence_p,
    inverse_weights,
    reduced_thomas,
)
from granflow.laws.kernels import Cells

#: bits of :attr:`Model.python_laws` (the laws called back in Python) and the codes the
#: callback :attr:`Model.python` is called with
PY_RHEOLOGY = 1
PY_CLOSURE = 2
PY_DRAG = 4

#: results of :func:`law_terms` / :func:`mobility_terms` (and of the Python callback)
LAW_OK = 0
LAW_NONFINITE = 1
#: the Python callback raised (the engine holds the exception)
LAW_RAISED = 2
#: a drag kernel gave a non-finite or non-positive resistance below ``phi_c``
LAW_BAD_DRAG = 3


class Model(NamedTuple):
    """What the step loop integrates: the grid and wall constants and the laws' kernels.

    ``rheology``, ``closure``, ``drag`` are first-class functions ``kernel(p, cells)`` of the
    one type ``void(float64[::1], Cells)``, with their parameters as ``float64[::1]`` arrays
    (:mod:`granflow.laws.parameters`: one compiled loop for any laws); ``python`` is the
    fallback callback ``int32(int64 code)`` and ``python_laws`` the mask of the ``PY_*`` laws
    it serves. ``const_drag``: ``R`` does not depend on ``phi`` (the mobility is computed
    once, and the reduced solve applies).
    """

    dz: float
    kappa: float
    phi_c: float
    const_drag: bool
    python_laws: int
    rheology: Any
    rheology_params: Any
    closure: Any
    closure_params: Any
    drag: Any
    drag_params: Any
    python: Any


class StepOptions(NamedTuple):
    """The numerical options of the step loop (``fixed_step`` 0: adaptive; ``max_step`` 0:
    no bound; ``record_constraint``: dense-output records solve ``q`` from the constraint at
    the interpolated ``v``, else take the interpolated ``q``)."""

    rtol: float
    atol: float
    newton_tol: float
    max_newton: int
    fixed_step: float
    max_step: float
    max_order: int
    record_constraint: bool


class History(NamedTuple):
    """The BDF history: row 0 the newest state, then older ones (``rows >= max_order + 1``)."""

    v: np.ndarray  # (rows, N) 1/phi
    q: np.ndarray  # (rows, N) ln P
    W: np.ndarray  # (rows,) integrated top-wall position H_wall
    t: np.ndarray  # (rows,) strains


class Landed(NamedTuple):
    """The states at the landing strains of one call (row ``k`` for target ``k``)."""

    v: np.ndarray
    q: np.ndarray
    W: np.ndarray
    h: np.ndarray  # the last step taken before the landing
    counters: np.ndarray  # (targets, 4) int64: the counters at the landing


class Records(NamedTuple):
    """The record strains of one call of :func:`advance_targets` (increasing)."""

    t: np.ndarray  # (m,) strains
    land: np.ndarray  # (m,) bool: landed on exactly (else filled by dense output)
    logJ_a: np.ndarray  # (m,) ln J_ext(s) = logJ_a + logJ_b s on the interval ending there
    logJ_b: np.ndarray


class Work(NamedTuple):
    """Work arrays of the step loop (allocated by the engine, so that the Python fallback
    sees the iterate ``v, q`` and the rate ``f``, and writes ``m, dm`` or ``cells``)."""

    f: np.ndarray
    fvL: np.ndarray
    fvD: np.ndarray
    fvU: np.ndarray
    fqL: np.ndarray
    fqD: np.ndarray
    fqU: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    r: np.ndarray
    x: np.ndarray
    Cp: np.ndarray
    dp: np.ndarray
    psi: np.ndarray
    vp: np.ndarray
    qp: np.ndarray
    v: np.ndarray
    q: np.ndarray
    iw: np.ndarray
    m: np.ndarray
    dm: np.ndarray
    cells: Cells

    @classmethod
    def empty(cls, n: int, phi_c: float) -> Work:
        """Work arrays for ``n`` cells; ``cells.q`` is the iterate ``q`` itself."""
        one = [np.zeros(n) for _ in range(7)]
        blocks = [np.zeros((n, 2, 2)) for _ in range(3)]
        rest = [np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2, 2)), np.zeros((n, 2))]
        more = [np.zeros(n) for _ in range(8)]
        q = more[4]
        c = Cells.empty(n, phi_c)._replace(q=q)
        return cls(*one, *blocks, *rest, *more, c)


#: the adaptive order selection (:func:`next_step`): the order and the accepted steps at it;
#: ``stalls``: the steps cut near the smallest step since a step last passed well above it
ORDER_STATE = np.dtype([("order", np.int64), ("steps", np.int64), ("stalls", np.int64)])
#: the Newton convergence memory (:func:`newton_accepts`): ``K = |d_2| / |d_1|^2`` (negative:
#: not measured) and the steps since it was measured
NEWTON_MEMORY = np.dtype([("K", np.float64), ("since", np.float64)])


def order_state():
    """A fresh :data:`ORDER_STATE` record (order 1, no step yet): a view the loop updates."""
    return np.array([(1, 0, 0)], dtype=ORDER_STATE)[0]


def newton_memory():
    """A fresh :data:`NEWTON_MEMORY` record (nothing measured): a view the loop updates."""
    return np.array([(-1.0, 0.0)], dtype=NEWTON_MEMORY)[0]


#: status codes of :func:`advance`
REACHED = 0
NEWTON_FAILED_FIXED = 1
STEP_TOO_SMALL_NEWTON = 2
STEP_TOO_SMALL_ERROR = 3
SINGULAR = 4
#: the step budget of the call is spent: the state is kept, call again to resume
PAUSED = 5
#: a fixed step put a cell at or above ``phi_c``
JAMMED_FIXED = 6
#: steps cut below the smallest step because every try put a cell at or above ``phi_c``
STEP_TOO_SMALL_JAMMED = 7
#: a law failed: the Python fallback raised (the engine re-raises it) or a drag kernel gave a
#: non-finite or non-positive resistance
LAWS_FAILED = 8

#: results of :func:`newton`
CONVERGED = 0
DIVERGED = 1
INADMISSIBLE = 2
LAW_FAILED = 3

#: smallest strain step ``H_MIN * max(H_FLOOR, t)``: relative to the strain (``t + h`` keeps
#: about two digits of ``h``); at strain 0 (the start) down to ``H_MIN * H_FLOOR``
H_MIN = 1e-14
H_FLOOR = 1e-16


#: a step cut to below STALL_STEP times the smallest step is a stall; STALL_CUTS stalls
#: without an accepted step above STALL_STEP times the smallest step fail the run (steps
#: cycling just above the smallest step, say at a cell held at ``phi_c``, would not advance)
STALL_STEP = 1e3
STALL_CUTS = 100


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def smallest_step(t):
    """The smallest strain step allowed at strain ``t`` (a step cut below it fails)."""
    return H_MIN * max(H_FLOOR, t)


#: ``q = ln P`` of an admissible state: ``P = e^q`` a normal positive finite number
Q_MIN = -708.0
Q_MAX = 709.0


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def admissible(v, q, phi_c):
    """Whether every cell has a finite ``v = 1/phi > 0`` with ``phi < phi_c`` (``v phi_c > 1``)
    and ``P = e^q`` positive and finite (``Q_MIN < q < Q_MAX``)."""
    for i in range(v.size):
        vi = v[i]
        if not (vi * phi_c > 1.0 and vi < np.inf):
            return False
        if not (Q_MIN < q[i] < Q_MAX):
            return False
    return True


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def copy_into(dst, src):
    """``dst[:] = src`` for two 1-d arrays of one size, element by element (an array
    assignment would compile numba's shape-mismatch error message into the loop)."""
    for i in range(dst.size):
        dst[i] = src[i]


#: the two-point (linear) interpolation of :func:`dense_record`, an ``int64`` rather than a
#: literal so that :func:`interpolate` has one specialisation
TWO = np.int64(2)


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def P_work(Cp):
    """An (N,) work view inside the (N, 2, 2) block work array."""
    return Cp[:, 0, 0]


#: a predicted (not measured) Newton convergence is trusted for at most this many steps
NEWTON_REFRESH = 10


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def newton_accepts(ns, it, nrm, prev, s, newton_tol):
    """Whether Newton stops after iteration ``it`` with an update of weighted norm ``nrm``
    (``prev``: the previous update's, ``s``: the damping of this one).

    It stops when the update is below ``newton_tol``, or, after the first iteration, when the
    quadratic convergence measured at the last step that needed a second iteration,
    ``K = |d_2| / |d_1|^2`` (kept in the :data:`NEWTON_MEMORY` record ``ns``), predicts the next
    update ``K |d_1|^2`` below ``newton_tol``. The prediction is re-measured at least every
    :data:`NEWTON_REFRESH` steps. With the exact Jacobian this saves the second iteration of
    most steps; the local error test sees any remaining Newton error (1% of the tolerance).
    """
    if s != 1.0:
        return False
    if it >= 2 and prev < np.inf and prev > 0.0:
        ns.K = nrm / (prev * prev)
        ns.since = 0.0
    if nrm <= newton_tol:
        return True
    if it == 1 and ns.K >= 0.0 and ns.since < NEWTON_REFRESH and ns.K * nrm * nrm <= newton_tol:
        ns.since += 1.0
        return True
    return False


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def mobility_terms(model, w):
    """``m = 1/R(phi)`` and ``dm/dv`` at the iterate ``w.v`` (a phi-dependent drag): the
    drag's kernel, or the Python fallback. Returns a ``LAW_*`` result."""
    if model.python_laws & PY_DRAG:
        return model.python(PY_DRAG)
    c = w.cells
    v = w.v
    for i in range(v.size):
        c.phi[i] = 1.0 / v[i]
    model.drag(model.drag_params, c)
    for i in range(v.size):
        phi = c.phi[i]
        R = c.R[i]
        dR = c.dR_dphi[i]
        if phi < model.phi_c and not (R > 0.0 and R < np.inf and math.isfinite(dR)):
            return LAW_BAD_DRAG
        w.m[i] = 1.0 / R
        w.dm[i] = dR * phi * phi / (R * R)
    return LAW_OK


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def law_terms(model, w):
    """The closure's ``F`` and partials at ``phi = 1/v``, ``phidot = -phi^2 f``, ``P = e^q``
    of the iterate (``w.cells.P`` already holds ``e^q``): the rheology's kernel, then the
    closure's (or the Python fallback for either). Returns a ``LAW_*`` result."""
    c = w.cells
    v = w.v
    n = v.size
    if model.python_laws & PY_CLOSURE:
        res = model.python(PY_CLOSURE)
        if res != LAW_OK:
            return res
    else:
        for i in range(n):
            phi = 1.0 / v[i]
            c.phi[i] = phi
            c.phidot[i] = -phi * phi * w.f[i]
        if model.python_laws & PY_RHEOLOGY:
            res = model.python(PY_RHEOLOGY)
            if res != LAW_OK:
                return res
        else:
            model.rheology(model.rheology_params, c)
        model.closure(model.closure_params, c)
    for i in range(n):
        if not (math.isfinite(c.F[i]) and math.isfinite(c.F_P[i])):
            return LAW_NONFINITE
    return LAW_OK


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def rates(model, w, Pext):
    """``P = e^q``, the mobility (a phi-dependent drag) and the volume rate ``f`` with its
    partials at the iterate ``(w.v, w.q)``. Returns ``(result, u_top)``: a ``LAW_*`` result
    (of the drag) and the top-wall velocity."""
    v, q = w.v, w.q
    P = w.cells.P
    for i in range(v.size):
        P[i] = math.exp(q[i])
    if not model.const_drag:
        res = mobility_terms(model, w)
        if res != LAW_OK:
            return res, 0.0
    ut = flux_divergence_p(
        v, P, w.m, w.dm, model.dz, Pext, model.kappa, w.f, w.fvL, w.fvD, w.fvU, w.fqL, w.fqD,
        w.fqU,
    )  # fmt: skip
    return LAW_OK, ut


@njit(cache=True, error_model="numpy", inline="always")
def newton(psi, c, Pext, iwq, model, opts, w, ns):
    """Newton for ``v - psi - c f = 0, F = 0`` from the predictor in ``(w.v, w.q)``
    (overwritten); ``w.iw`` holds the error weights of ``v``.

    ``ns`` is the convergence memory of :func:`newton_accepts`. Returns ``(result,
    iterations, u_top)``: :data:`CONVERGED`, :data:`DIVERGED` (no convergence, divergence, a
    singular or non-finite system), :data:`INADMISSIBLE` (an iterate or the converged state
    has a cell at or above ``phi_c``, or a non-finite or non-positive ``1/phi`` or ``P``: the
    step is cut, never the state clipped) or :data:`LAW_FAILED` (the Python fallback raised,
    or a drag kernel gave an invalid resistance: the run stops).
    """
    v, q, x, iw = w.v, w.q, w.x, w.iw
    P = w.cells.P
    phi_c = model.phi_c
    n = v.size
    prev = np.inf
    for it in range(1, opts.max_newton + 1):
        res, _ = rates(model, w, Pext)
        if res == LAW_NONFINITE:
            return DIVERGED, it, 0.0
        if res != LAW_OK:
            return LAW_FAILED, it, 0.0
        res = law_terms(model, w)
        if res == LAW_NONFINITE:
            return DIVERGED, it, 0.0
        if res != LAW_OK:
            return LAW_FAILED, it, 0.0
        cl = w.cells
        assemble_step_p(
            v, P, psi, c, w.f, w.fvL, w.fvD, w.fvU, w.fqL, w.fqD, w.fqU, cl.F, cl.F_phi,
            cl.F_phidot, cl.F_P, w.A, w.B, w.C, w.r,
        )  # fmt: skip
        # a constant drag: v couples only within a cell (the reduced solve)
        solved = model.const_drag and reduced_thomas(
            w.A, w.B, w.C, w.r, x, P_work(w.Cp), w.dp[:, 0]
        )
        if not solved and not block_thomas_work(w.A, w.B, w.C, w.r, x, w.Cp, w.dp):
            return DIVERGED, it, 0.0
        s = 1.0
        big = 0.0
        for i in range(n):
            a = abs(x[i, 1])
            if a > big:
                big = a
        if big > 2.0:
            s = 2.0 / big
        for i in range(n):
            dv = -x[i, 0]
            if dv < -0.5 * v[i]:
                s = min(s, -0.5 * v[i] / dv)
        acc = 0.0
        for i in range(n):
            dv = -s * x[i, 0]
            dq = -s * x[i, 1]
            v[i] += dv
            q[i] += dq
            e = dv * iw[i]
            acc += e * e
            e = dq * iwq
            acc += e * e
        nrm = math.sqrt(acc / (2 * n))
        if not math.isfinite(nrm):
            return DIVERGED, it, 0.0
        if not admissible(v, q, phi_c):
            return INADMISSIBLE, it, 0.0
        if newton_accepts(ns, it, nrm, prev, s, opts.newton_tol):
            res, ut = rates(model, w, Pext)
            if res == LAW_NONFINITE:
                return DIVERGED, it, 0.0
            if res != LAW_OK:
                return LAW_FAILED, it, 0.0
            for i in range(n):
                v[i] = psi[i] + c * w.f[i]
            if not admissible(v, q, phi_c):
                return INADMISSIBLE, it, 0.0
            return CONVERGED, it, ut
        if it >= 3 and nrm > prev:
            return DIVERGED, it, 0.0
        prev = nrm if s == 1.0 else np.inf
    return DIVERGED, opts.max_newton, 0.0


#: largest step growth per step at orders 1..5 (variable-step BDF zero stability: below the
#: ratio bounds 1 + sqrt(2), 1.618, 1.280, 1.127 of Grigorieff for orders 2..5)
GROWTH = (2.0, 2.0, 1.5, 1.25, 1.12)


#: safety factors of the step proposal at orders 1..5
SAFETY = (0.9, 0.9, 0.9, 0.8, 0.7)


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def step_factor(err, p):
    """The step ratio ``SAFETY_p err^(-1/(p + 1))`` an error ``err`` of order ``p`` allows
    (``inf`` for a zero error)."""
    if err > 0:
        return SAFETY[p - 1] * err ** (-1.0 / (p + 1))
    return np.inf


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def growth(k):
    """Largest step ratio after a step at order ``k``."""
    return GROWTH[k - 1]


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def lagrange_weights(ht, npts, t, out):
    """Weights of the polynomial through the history points ``ht[:npts]`` evaluated at ``t``:
    ``y(t) = sum_j out[j] y_j`` (the predictors of :func:`bdf_setup` and the order selection)."""
    for j in range(npts):
        num = 1.0
        den = 1.0
        for mm in range(npts):
            if mm != j:
                num *= t - ht[mm]
                den *= ht[j] - ht[mm]
        out[j] = num / den


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _predictor_difference(hv, hq, ht, nh, t_new, npts, v, q, iw, iwq):
    """Weighted RMS norm of ``e_p (y - y_pred)`` for the polynomial predictor through the last
    ``npts`` points (order ``p = npts - 1`` BDF error constant ``e_p``, as in
    :func:`bdf_setup`); ``inf`` when the history is too short or has a node gap."""
    if npts < 2 or npts > nh:
        return np.inf
    h = t_new - ht[0]
    for j in range(npts - 1):
        if ht[j] - ht[j + 1] < 1e-3 * h:
            return np.inf
    p = npts - 1
    a0 = 0.0
    for j in range(p):
        a0 += 1.0 / (t_new - ht[j])
    e = 1.0 / (a0 * (t_new - ht[p]))
    wts = np.empty(npts)
    lagrange_weights(ht, npts, t_new, wts)
    n = v.size
    acc = 0.0
    for i in range(n):
        a1 = 0.0
        a2 = 0.0
        for j in range(npts):
            a1 += wts[j] * hv[j, i]
            a2 += wts[j] * hq[j, i]
        a1 = max(a1, 0.5 * hv[0, i])
        d = e * (v[i] - a1) * iw[i]
        acc += d * d
        d = e * (q[i] - a2) * iwq
        acc += d * d
    return math.sqrt(acc / (2 * n))


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def next_step(hv, hq, ht, nh, t_new, k, err, h_try, v, q, iw, iwq, max_order, ostate):
    """The step after an accepted adaptive step of order ``k`` and scaled error ``err`` (the
    history ``hv, hq, ht`` not yet shifted), with order selection.

    ``ostate`` is the :data:`ORDER_STATE` record. After ``k + 1`` steps at order ``k`` the local
    errors the orders ``k - 1`` and ``k + 1`` would have made on this step are estimated from
    the predictors through the last ``k`` and ``k + 2`` points (the ``k``-th and
    ``(k + 2)``-th divided differences of the solution), and the order whose error allows the
    largest next step, ``err_p^(-1/(p + 1))``, is taken (ties: the lower order; differences at
    round-off level thus keep the order low). The step grows by at most :data:`GROWTH` of the
    new order. Returns the next step.
    """
    ostate.steps += 1
    best = k
    fac = step_factor(err, k)
    if ostate.steps >= k + 1:
        if k > 1:
            e_lo = _predictor_difference(hv, hq, ht, nh, t_new, k, v, q, iw, iwq)
            f_lo = step_factor(e_lo, k - 1)
            if f_lo >= fac:
                best = k - 1
                fac = f_lo
        if k < max_order:
            e_hi = _predictor_difference(hv, hq, ht, nh, t_new, k + 2, v, q, iw, iwq)
            f_hi = step_factor(e_hi, k + 1)
            if e_hi < np.inf and f_hi > fac:
                best = k + 1
                fac = f_hi
        if best != k:
            ostate.order = best
            ostate.steps = 0
    return h_try * min(growth(best), max(0.2, fac))


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def drop_order(ostate):
    """After a Newton failure: one order lower, the count at constant order restarts."""
    if ostate.order > 1:
        ostate.order -= 1
    ostate.steps = 0


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def retry_step(hv, hq, ht, nh, t_new, k, err, h_try, v, q, iw, iwq, ostate):
    """The retried step after the error test of an order-``k`` step failed (``err > 1``).

    As in CVODE, the order drops by one when the error the order ``k - 1`` would have made
    (predictor through the last ``k`` points) allows the larger retry; the count at constant
    order restarts. Returns the retried step (at most 10 times smaller).
    """
    fac = step_factor(err, k)
    if k > 1:
        e_lo = _predictor_difference(hv, hq, ht, nh, t_new, k, v, q, iw, iwq)
        f_lo = step_factor(e_lo, k - 1)
        if f_lo > fac:
            ostate.order = k - 1
            fac = f_lo
    ostate.steps = 0
    return h_try * min(1.0, max(0.1, fac))


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def bdf_setup(ht, nh, t_new, max_order, cpsi, cpred):
    """Coefficients of one variable-step BDF step to ``t_new`` from the history strains ``ht``
    (row 0 newest, ``nh`` valid rows).

    The order is ``k = min(max_order, nh)``; the BDF-k formula (the derivative at ``t_new`` of
    the interpolant through ``t_new`` and the ``k`` last points equals ``f``) is written
    ``y = psi + c f(y)`` with ``psi = sum_j cpsi[j] y_j``. The predictor is the polynomial
    through the last ``mp`` points (``mp = k + 1`` when the history allows and no node gap is
    below 1e-3 of the step, fewer otherwise; ``mp = 0`` after a restart: the caller then uses
    ``y_n + h y'_n``), ``y_pred = sum_j cpred[j] y_j``. The local error is estimated as
    ``e (y - y_pred)``, ``e = c / (t_new - t_{n-k})`` (exact leading term when
    ``mp = k + 1``; a pessimistic stand-in otherwise).

    Returns ``(k, c, mp, e)``.
    """
    k = min(max_order, nh)
    tau0 = t_new
    a0 = 0.0
    for j in range(k):
        a0 += 1.0 / (tau0 - ht[j])
    c = 1.0 / a0
    for j in range(k):
        num = 1.0
        den = ht[j] - tau0
        for mm in range(k):
            if mm != j:
                num *= tau0 - ht[mm]
                den *= ht[j] - ht[mm]
        cpsi[j] = -c * num / den
    if nh == 1:
        return k, c, 0, 0.0
    h = tau0 - ht[0]
    mp = min(k + 1, nh)
    for j in range(mp - 1):
        if ht[j] - ht[j + 1] < 1e-3 * h:
            mp = j + 1
            break
    lagrange_weights(ht, mp, tau0, cpred)
    last = mp - 1
    if mp == k + 1:
        e = c / (tau0 - ht[last])
    elif mp >= 2:
        e = c / ((tau0 - ht[last]) + (ht[last - 1] - ht[last]))
    else:
        e = c / (2.0 * h)
    return k, c, mp, e


@njit(cache=True, error_model="numpy", inline="always")
def advance(t, target, h, hist, nh, f_n, logJ_a, logJ_b, model, opts, counters, w, ostate, ns,
            budget, records, done, out):  # fmt: skip
    """Advance the BDF history from ``t`` to ``target`` (landed on exactly), or until the
    step budget is spent, filling the dense-output records on the way.

    Parameters
    ----------
    t, target, h : float
        Current strain, landing strain, proposed step.
    hist : History
        The BDF history (updated in place).
    nh : int
        Number of valid history states (1 after a (re)start).
    f_n : (N,) array
        ``dv/dt`` at the newest state (the backward-Euler predictor after a restart).
    logJ_a, logJ_b : float
        ``ln J_ext(t) = logJ_a + logJ_b t`` on ``(t, target]`` (log-linear ramps, constants).
    model : Model
        The grid, the wall and the laws' kernels.
    opts : StepOptions
    counters : (4,) int64 array
        Accepted steps, rejected steps, Newton iterations of the steps (incremented; not those
        of the records' constraint solves); the order of the last accepted step.
    w : Work
        Work arrays.
    ostate : ORDER_STATE record
        The order and the accepted steps at that order of the adaptive order selection
        (:func:`next_step`; order 1, no step after a restart). Fixed steps take the order
        ``min(max_order, nh)``.
    ns : NEWTON_MEMORY record
        The Newton convergence memory (:func:`newton_accepts`).
    budget : (1,) int64 array
        Step attempts (accepted or rejected) left in this call, decremented. At 0 the call
        returns :data:`PAUSED` before the next attempt with everything the loop needs in
        its arguments and results (``t, h, nh``, the history, ``ostate``, ``ns``): calling
        again with them continues exactly as if it had not stopped, so the trajectory does
        not depend on the budget.
    records : Records
        The record strains of the call with their ``ln J_ext`` coefficients; those from index
        ``done`` up to (not including) the one of ``target`` lie in ``(t, target)`` and are
        filled in ``out`` (a :class:`Landed`) by :func:`dense_record` as the steps, which they
        do not bound, cross them.
    done : int
        The records of the call filled so far.

    Returns
    -------
    (status, t, h, nh, last_h, done)
    """
    hv, hq, hW, ht = hist
    n = hv.shape[1]
    cpsi = np.empty(hv.shape[0])
    cpred = np.empty(hv.shape[0])
    iw = w.iw
    iwq = 1.0 / (opts.atol + opts.rtol)
    fixed = opts.fixed_step
    max_step = opts.max_step
    max_order = opts.max_order
    adaptive = fixed == 0.0
    psi, vp, qp, v, q = w.psi, w.vp, w.qp, w.v, w.q
    last_h = 0.0
    while t < target:
        if budget[0] <= 0:
            return PAUSED, t, h, nh, last_h, done
        budget[0] -= 1
        rem = target - t
        if max_step > 0.0 and h > max_step:
            h = max_step
        if rem <= h * (1.0 + 1e-9):
            h_try = rem
            t_new = target
        elif adaptive and rem < 2.0 * h:
            h_try = 0.5 * rem
            t_new = t + h_try
        else:
            h_try = h
            t_new = t + h
        Pext = math.exp(-(logJ_a + logJ_b * t_new))
        k, c, mp, e = bdf_setup(ht, nh, t_new, ostate.order if adaptive else max_order, cpsi, cpred)
        psiW = 0.0
        for j in range(k):
            psiW += cpsi[j] * hW[j]
        # psi, the predictor and the Newton start in one pass over the cells
        for i in range(n):
            acc = 0.0
            for j in range(k):
                acc += cpsi[j] * hv[j, i]
            psi[i] = acc
            if mp == 0:  # backward Euler after a restart: predictor v_n + h v'_n
                a1 = hv[0, i] + h_try * f_n[i]
                a2 = hq[0, i]
            else:
                a1 = 0.0
                a2 = 0.0
                for j in range(mp):
                    a1 += cpred[j] * hv[j, i]
                    a2 += cpred[j] * hq[j, i]
                # an extrapolated volume per particle must stay positive
                a1 = max(a1, 0.5 * hv[0, i])
            vp[i] = a1
            qp[i] = a2
            v[i] = a1
            q[i] = a2
        inverse_weights(hv[0], opts.rtol, opts.atol, iw)
        res, its, ut = newton(psi, c, Pext, iwq, model, opts, w, ns)
        counters[2] += its
        if res == LAW_FAILED:
            return LAWS_FAILED, t, h_try, nh, last_h, done
        if res != CONVERGED:
            counters[1] += 1
            if not adaptive:
                if res == INADMISSIBLE:
                    return JAMMED_FIXED, t, h_try, nh, last_h, done
                return NEWTON_FAILED_FIXED, t, h_try, nh, last_h, done
            drop_order(ostate)
            h = 0.25 * h_try
            if h < STALL_STEP * smallest_step(t):
                ostate.stalls += 1
            if h < smallest_step(t) or ostate.stalls >= STALL_CUTS:
                if res == INADMISSIBLE:
                    return STEP_TOO_SMALL_JAMMED, t, h, nh, last_h, done
                return STEP_TOO_SMALL_NEWTON, t, h, nh, last_h, done
            continue
        err = 0.0
        p = k
        if adaptive:
            acc = 0.0
            if mp == 0:
                for i in range(n):
                    d = 0.5 * (v[i] - vp[i]) * iw[i]
                    acc += d * d
                err = math.sqrt(acc / n)
            else:
                for i in range(n):
                    d = e * (v[i] - vp[i]) * iw[i]
                    acc += d * d
                    d = e * (q[i] - qp[i]) * iwq
                    acc += d * d
                err = math.sqrt(acc / (2 * n))
            if err > 1.0:
                counters[1] += 1
                h = retry_step(hv, hq, ht, nh, t_new, k, err, h_try, v, q, iw, iwq, ostate)
                if h < smallest_step(t):
                    return STEP_TOO_SMALL_ERROR, t, h, nh, last_h, done
                continue
        # accept: the next step (order selection on the unshifted history), shift the history
        if adaptive:
            if mp == k + 1:
                h = next_step(
                    hv, hq, ht, nh, t_new, k, err, h_try, v, q, iw, iwq, max_order, ostate
                )
            else:
                ostate.steps += 1
                fac = step_factor(err, p)
                h = h_try * min(growth(k), max(0.2, fac))
        else:
            h = fixed
        counters[0] += 1
        counters[3] = k
        if h_try >= STALL_STEP * smallest_step(t):
            ostate.stalls = 0
        t = t_new
        last_h = h_try
        rows = hv.shape[0]
        for j in range(rows - 1, 0, -1):
            ht[j] = ht[j - 1]
            hW[j] = hW[j - 1]
            for i in range(n):
                hv[j, i] = hv[j - 1, i]
                hq[j, i] = hq[j - 1, i]
        for i in range(n):
            hv[0, i] = v[i]
            hq[0, i] = q[i]
        ht[0] = t_new
        hW[0] = psiW + c * ut
        if nh < rows:
            nh += 1
        # the records this step crossed, from its interpolating polynomial (order k)
        while records.t[done] <= t_new and records.t[done] < target:
            if dense_record(done, records, hist, k + 1, model, opts, w, out) < 0:
                return LAWS_FAILED, t, h, nh, last_h, done
            out.h[done] = h_try
            copy_into(out.counters[done], counters)
            done += 1
    return REACHED, t, h, nh, last_h, done


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def interpolate(hist, npts, s, wts, v, q):
    """The history's polynomial through its newest ``npts`` points at strain ``s``: ``v, q``
    written, ``W`` returned."""
    hv, hq, hW, ht = hist
    lagrange_weights(ht, npts, s, wts)
    W = 0.0
    for j in range(npts):
        W += wts[j] * hW[j]
    for i in range(v.size):
        a1 = 0.0
        a2 = 0.0
        for j in range(npts):
            a1 += wts[j] * hv[j, i]
            a2 += wts[j] * hq[j, i]
        v[i] = a1
        q[i] = a2
    return W


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
def constraint_correction(Pext, model, w):
    """One Newton iteration on the constraint ``G(v, q) = 0`` for ``q`` at fixed ``v``, from
    ``(w.v, w.q)`` (``w.q`` updated; the update damped to ``|dq| <= 2``).

    At fixed ``v`` the step system of :func:`newton` with ``c = 0`` leaves ``dv = 0`` and the
    tridiagonal ``G_q dq = G`` (the ``q`` rows of :func:`assemble_step_p`), solved here by the
    Thomas algorithm. Returns a ``LAW_*`` result, :data:`LAW_NONFINITE` also for a singular
    system or an inadmissible update (``w.q`` is then left unspecified).
    """
    res, _ = rates(model, w, Pext)
    if res != LAW_OK:
        return res
    res = law_terms(model, w)
    if res != LAW_OK:
        return res
    v, q, cl = w.v, w.q, w.cells
    assemble_step_p(
        v, cl.P, v, 0.0, w.f, w.fvL, w.fvD, w.fvU, w.fqL, w.fqD, w.fqU, cl.F, cl.F_phi,
        cl.F_phidot, cl.F_P, w.A, w.B, w.C, w.r,
    )  # fmt: skip
    A, B, C, r = w.A, w.B, w.C, w.r
    cp, dp, x = w.dp[:, 0], w.dp[:, 1], w.x[:, 1]
    n = v.size
    m = B[0, 1, 1]
    if not (m != 0.0 and math.isfinite(m)):
        return LAW_NONFINITE
    cp[0] = C[0, 1, 1] / m
    dp[0] = r[0, 1] / m
    for i in range(1, n):
        m = B[i, 1, 1] - A[i, 1, 1] * cp[i - 1]
        if not (m != 0.0 and math.isfinite(m)):
            return LAW_NONFINITE
        cp[i] = C[i, 1, 1] / m
        dp[i] = (r[i, 1] - A[i, 1, 1] * dp[i - 1]) / m
    x[n - 1] = dp[n - 1]
    for i in range(n - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]
    big = 0.0
    for i in range(n):
        big = max(big, abs(x[i]))
    if not math.isfinite(big):
        return LAW_NONFINITE
    s = 1.0 if big <= 2.0 else 2.0 / big
    for i in range(n):
        q[i] -= s * x[i]
    if not admissible(v, q, model.phi_c):
        return LAW_NONFINITE
    return LAW_OK


@njit(cache=True, error_model="numpy", inline="always")
def dense_record(k, records, hist, npts, model, opts, w, out):
    """Fill record ``k`` of ``out`` at a strain inside the last accepted step, from the BDF
    interpolating polynomial of that step (its order ``npts - 1``, through the newest
    ``npts`` history points), as scipy's ``BdfDenseOutput`` does.

    ``v = 1/phi`` and the wall position ``W`` are interpolated (linear in the history, so
    ``H = sum v dz`` equals ``W`` to round-off, as at the steps); ``q = ln P`` is then solved
    from the constraint ``G(v, q) = 0`` at the interpolated ``v`` by one Newton iteration from
    the interpolated ``q`` (:func:`constraint_correction`: the interpolated ``q`` is within the
    interpolation error, below the local error, and the iteration leaves about its square), so
    that the pressure is consistent with the state as at a step. A record on the newest
    history point is that state. If the interpolated ``v`` is not admissible (an overshoot
    near ``phi_c``), the linear interpolation between the step's ends (admissible, as both
    ends are) is taken; if the correction fails, the interpolated ``q`` is kept. The step
    loop's work arrays are overwritten, its history and memories are not, so the records
    never change the steps. With ``opts.record_constraint`` false the interpolated ``q`` is
    taken as it is (its constraint residual is of the interpolation error). Returns 0, or -1
    if a law failed.
    """
    s = records.t[k]
    hv, hq, hW, ht = hist
    if s == ht[0]:
        copy_into(out.v[k], hv[0])
        copy_into(out.q[k], hq[0])
        out.W[k] = hW[0]
        return 0
    psi, qi, v, q = w.psi, w.qp, w.v, w.q
    wts = np.empty(npts)
    W = interpolate(hist, npts, s, wts, psi, qi)
    if not admissible(psi, qi, model.phi_c):
        W = interpolate(hist, TWO, s, wts, psi, qi)
    if not opts.record_constraint:
        copy_into(out.v[k], psi)
        copy_into(out.q[k], qi)
        out.W[k] = W
        return 0
    for i in range(v.size):
        v[i] = psi[i]
        q[i] = qi[i]
    Pext = math.exp(-(records.logJ_a[k] + records.logJ_b[k] * s))
    res = constraint_correction(Pext, model, w)
    if res != LAW_OK and res != LAW_NONFINITE:
        return -1
    copy_into(out.v[k], psi)
    copy_into(out.q[k], q if res == LAW_OK else qi)
    out.W[k] = W
    return 0


@njit(cache=True, error_model="numpy")
def advance_targets(t, records, h, hist, nh, f_n, model, opts, counters, out, w, ostate, ns,
                    budget):  # fmt: skip
    """:func:`advance` through the record strains ``records.t`` in turn (no jump inside: a
    jump may only be the last one), storing the state at each in ``out`` (a :class:`Landed`).

    A record with ``records.land`` set is landed on (the steps end there); the others are
    filled from the BDF polynomial of the step that crosses them (:func:`dense_record`). The
    last record of a call is landed on.

    Returns ``(status, done, t, h, nh)``: ``done`` records were filled; with :data:`PAUSED`
    the state is on the way to record ``done`` (call again from there).
    """
    done = np.int64(0)  # typed int64 from the start: one specialisation of advance
    last_h = 0.0
    m = records.t.size
    while done < m:
        e = done
        while e < m - 1 and not records.land[e]:
            e += 1
        status, t, h, nh, lh, done = advance(
            t, records.t[e], h, hist, nh, f_n, records.logJ_a[e], records.logJ_b[e], model, opts,
            counters, w, ostate, ns, budget, records, done, out,
        )  # fmt: skip
        if lh > 0.0:
            last_h = lh
        if status != REACHED:
            return status, done, t, h, nh
        t = records.t[e]
        copy_into(out.v[e], hist.v[0])
        copy_into(out.q[e], hist.q[0])
        out.W[e] = hist.W[0]
        out.h[e] = last_h
        copy_into(out.counters[e], counters)
        done = e + 1
    return REACHED, done, t, h, nh
