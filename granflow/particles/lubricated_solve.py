"""The lubricated velocity solve of the time loop, all in numba: a solve *state* per pair list.

A state (:meth:`granflow.particles.resistance.LubricatedSystem.numba_state`) is a
:class:`SolveState`: the pattern and scatter map of
:func:`granflow.particles.assembly.build_pattern`, the block graph, ordering and 3x3-block
``L D L^T`` arrays of :mod:`granflow.particles.sparse_linalg`
(:func:`~granflow.particles.direct_solvers.block_ldl_setup`), the assembled matrix and
right-hand side, the last solution (the warm start) and a parameter record
(:data:`LUB_DTYPE`).
:func:`solve_lubricated` does one solve (assembly, then :func:`solve_state`: a CG
preconditioned by the last factorisation, warm-started, and a fresh factorisation when that
needs more than ``refactor_iterations``); :func:`solve_again` solves the same matrix for
another right-hand side (ROS2's third stage).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from granflow.particles.assembly import assemble_system
from granflow.particles.sparse_linalg import (
    block_ldl_numeric,
    block_ldl_solve,
    csr_matvec,
    pcg_ldl,
)
from granflow.particles.step_loop import record


class SolveState(NamedTuple):
    """A numba solve state (module docstring); a checkpoint keeps its fields by name."""

    indptr: np.ndarray  #: CSR pattern of the system
    indices: np.ndarray
    slots: np.ndarray  #: scatter map of the pair blocks into ``data``
    diag_slots: np.ndarray  #: the 3x3 diagonal blocks in ``data``
    bptr: np.ndarray  #: the 3x3 block graph of the pattern and its map into ``data``
    bidx: np.ndarray
    bslot: np.ndarray
    perm: np.ndarray  #: fill-reducing block ordering and its inverse
    iperm: np.ndarray
    lp: np.ndarray  #: block ``L D L^T``: block column pointers, elimination tree,
    parent: np.ndarray  #: block rows, 3x3 blocks of ``L``, the 3x3 ``L D L^T`` of ``D``'s blocks
    li: np.ndarray
    lx: np.ndarray
    dfac: np.ndarray
    data: np.ndarray  #: the assembled matrix
    rhs: np.ndarray  #: the assembled right-hand side
    x: np.ndarray  #: the last solution (the warm start)
    prm: np.record  #: parameters and counters (:data:`LUB_DTYPE`)


#: the parameters and counters of a numba solve state
#: (:meth:`~granflow.particles.resistance.LubricatedSystem.numba_state`)
LUB_DTYPE = np.dtype(
    [
        ("delta", np.float64),  #: lubrication regularisation
        ("cutoff", np.float64),  #: cut-off reduced gap
        ("continuous", np.bool_),  #: gap functions shifted to vanish at the cut-off
        ("reuse", np.bool_),  #: factor reuse: a CG preconditioned by the held factorisation
        ("reuse_tol", np.float64),  #: that CG's relative residual
        ("refactor_iterations", np.int64),  #: its iteration cap before a fresh factorisation
        ("wall_slot", np.int64),  #: the wall's diagonal entry in ``data`` (-1: none)
        ("check_tol", np.float64),  #: largest relative residual of a direct solve
        ("factored", np.bool_),  #: a factorisation is held
        ("iterations", np.int64),  #: CG iterations of the last solve
        ("factorisations", np.int64),  #: factorisations so far
        ("residual", np.float64),  #: relative residual of the last solve
        ("current", np.bool_),  #: the held factorisation is that of the present ``data``
    ]
)
#: fields of :data:`LUB_DTYPE` in a checkpoint's flat array of a solve state's ``prm``
LUB_PARAM_SIZE = len(LUB_DTYPE.names)


def cold_copy(state: SolveState, continuous: bool) -> SolveState:
    """A solve state on ``state``'s pattern and ordering (shared, read only) with its own
    numerical arrays, no factorisation held and the gap functions ``continuous``: its first
    solve factorises afresh, exactly as that of a new state for the same pair list
    (:meth:`~granflow.particles.resistance.LubricatedSystem.numba_state`), and ``state`` is left as
    it was."""
    src = state.prm
    prm = record(
        LUB_DTYPE,
        delta=src.delta,
        cutoff=src.cutoff,
        continuous=bool(continuous),
        reuse=src.reuse,
        reuse_tol=src.reuse_tol,
        refactor_iterations=src.refactor_iterations,
        wall_slot=src.wall_slot,
        check_tol=src.check_tol,
    )
    return state._replace(
        li=np.zeros_like(state.li),
        lx=np.zeros_like(state.lx),
        dfac=np.zeros_like(state.dfac),
        data=np.zeros_like(state.data),
        rhs=np.zeros_like(state.rhs),
        x=np.zeros_like(state.x),
        prm=prm,
    )


@njit(cache=True)
def solve_state(state):
    """Solve the system assembled in ``state`` (its ``data`` and ``rhs``) into its ``x``.

    With factor reuse on and a factorisation held, first a CG preconditioned by it, warm-started
    from ``x``; else (or when that needs more than ``refactor_iterations``) a fresh numba
    3x3-block ``L D L^T`` factorisation. Returns 0 (solved), 1 (matrix not positive definite) or 2
    (residual above ``check_tol``); ``prm.current`` says whether the held factorisation is
    that of the present ``data``.
    """
    (indptr, indices, _, _, _, _, _, perm, _, lp, _, li, lx, dfac, data, rhs, x, prm) = state
    n = rhs.shape[0]
    done = False
    if prm.reuse and prm.factored:
        xs = x.copy()
        status, it, res = pcg_ldl(
            indptr,
            indices,
            data,
            rhs,
            xs,
            lp,
            li,
            lx,
            dfac,
            perm,
            prm.reuse_tol,
            prm.refactor_iterations,
        )
        if status == 0:
            x[:] = xs
            prm.current = False
            prm.iterations = it
            prm.residual = res
            done = True
    if not done:
        if not _factor(state):
            return 1
        prm.iterations = 0
        xs = np.empty(n)
        res = _direct_solve(state, rhs, xs)
        if not res <= prm.check_tol:
            return 2
        prm.residual = res
        x[:] = xs
    return 0


@njit(cache=True)
def _factor(state):
    """Factorise ``state``'s matrix afresh; False if it is not positive definite."""
    (_, _, _, _, bptr, bidx, bslot, perm, iperm, lp, parent, li, lx, dfac, data, _, _, prm) = state
    n = state.rhs.shape[0]
    prm.factored = False
    prm.current = False
    nb = perm.shape[0]
    if block_ldl_numeric(n, bptr, bidx, bslot, data, perm, iperm, lp, parent, li, lx, dfac) < nb:
        return False
    prm.factored = True
    prm.current = True
    prm.factorisations += 1
    return True


@njit(cache=True)
def _direct_solve(state, b, x):
    """``x`` from the held factorisation for ``b``; returns the relative residual with the
    present matrix."""
    (indptr, indices, _, _, _, _, _, perm, _, lp, _, li, lx, dfac, data, _, _, _) = state
    n = b.shape[0]
    work = np.empty(3 * perm.shape[0])
    block_ldl_solve(n, lp, li, lx, dfac, perm, b, x, work)
    q = np.empty(n)
    csr_matvec(indptr, indices, data, x, q)
    rr = 0.0
    bb = 0.0
    for k in range(n):
        rr += (b[k] - q[k]) ** 2
        bb += b[k] * b[k]
    return math.sqrt(rr / bb) if bb > 0.0 else math.sqrt(rr)


@njit(cache=True)
def solve_again(state, b, x):
    """Solve the matrix already in ``state`` for another right-hand side ``b`` into ``x``.

    The held factorisation is used directly when it is that of the present ``data``
    (``prm.current``), else as the preconditioner of a CG started from ``x``; if that does
    not converge within ``refactor_iterations`` the matrix is factorised afresh. Returns the
    status of :func:`solve_state`.
    """
    (indptr, indices, _, _, _, _, _, perm, _, lp, _, li, lx, dfac, data, _, _, prm) = state
    if prm.factored and not prm.current:
        status, it, _ = pcg_ldl(
            indptr, indices, data, b, x, lp, li, lx, dfac, perm, prm.reuse_tol,
            prm.refactor_iterations,
        )  # fmt: skip
        prm.iterations += it
        if status == 0:
            return 0
    if not prm.current and not _factor(state):
        return 1
    if not _direct_solve(state, b, x) <= prm.check_tol:
        return 2
    return 0


@njit(cache=True)
def write_velocities(x, pos, n_mobile, top_start, shear, vel, omega):
    """Full velocities ``vel, omega`` of the mobile disks from the non-affine unknowns ``x``;
    returns ``(vmax, v_y)``: the largest non-affine speed and the top wall's velocity."""
    n = x.shape[0]
    vmax = 0.0
    for i in range(n_mobile):
        ux = x[3 * i]
        uy = x[3 * i + 1]
        vel[i, 0] = shear * pos[i, 1] + ux
        vel[i, 1] = uy
        omega[i] = x[3 * i + 2] - 0.5 * shear
        sp_ = math.sqrt(ux * ux + uy * uy)
        if sp_ > vmax:
            vmax = sp_
    vy = x[n - 1] if top_start < pos.shape[0] else 0.0
    return vmax, vy


@njit(cache=True)
def assemble_state(state, pos, radii, pairs, width, c_t, c_r, n_mobile, top_start, shear, u_top,
                   force, torque, wall_force_y, kappa_lx, contact_lub=-1.0):  # fmt: skip
    """:func:`assemble_system` into the ``data`` and ``rhs`` of a numba solve ``state``, with
    its lubrication parameters and scatter map; ``contact_lub`` the squeeze function in contact
    (it depends on ``k_n``, so the caller passes it: negative, the default, for the lubrication
    frozen at zero gap)."""
    prm = state.prm
    assemble_system(
        pos, radii, pairs, width, n_mobile, top_start, shear, u_top, c_t, c_r, force, torque,
        wall_force_y, kappa_lx, prm.delta, prm.cutoff, prm.continuous,
        state.slots, state.diag_slots, prm.wall_slot, state.data, state.rhs,
        contact_lub,
    )  # fmt: skip


@njit(cache=True)
def solve_lubricated(
    force,
    torque,
    pos,
    radii,
    pairs,
    width,
    c_t,
    c_r,
    n_mobile,
    top_start,
    shear,
    u_top,
    wall_force_y,
    kappa_lx,
    state,
    vel,
    omega,
    contact_lub=-1.0,
):
    """Lubricated velocity solve callable from a numba time loop (the drop-in for
    :func:`~granflow.particles.resistance.solve_drag_only`, plus the top wall).

    ``state`` is :meth:`~granflow.particles.resistance.LubricatedSystem.numba_state` for the current
    pair list (its numba LDL factorisation is reused as a CG preconditioner while that converges
    within ``refactor_iterations``). Writes the full velocities ``vel (>=N, 2)`` and ``omega
    (>=N,)`` of the mobile disks. Returns ``(vmax, v_y, status)``: the largest non-affine speed, the
    top wall's vertical velocity, and 0 (solved), 1 (matrix not positive definite) or 2 (residual
    above ``check_tol``): on a non-zero status nothing is written and the caller must stop.
    ``contact_lub``: the squeeze function in contact (:func:`assemble_state`).
    """
    assemble_state(
        state, pos, radii, pairs, width, c_t, c_r, n_mobile, top_start, shear, u_top, force,
        torque, wall_force_y, kappa_lx, contact_lub,
    )  # fmt: skip
    status = solve_state(state)
    if status != 0:
        return 0.0, 0.0, status
    vmax, vy = write_velocities(state.x, pos, n_mobile, top_start, shear, vel, omega)
    return vmax, vy, 0
