"""The velocity solve ``R_FU (U - U_inf) = F`` of the overdamped force and torque balance.

Mari et al. (2014), paper appendix A: ``F_H + F_C + F_ext = 0`` with the hydrodynamic force
``F_H = -R_FU (U - U_inf) + R_FE : E_inf``. ``F`` here is every non-hydrodynamic force and
torque on the mobile disks (contact springs), in engine units (length ``a``, ``eta_f = 1``,
time ``1/gammadot``; the Stokes drag is ``6 pi a_i`` and ``8 pi a_i^3``). Background flow:
``U_inf = (shear * y, 0)``, ``Omega_inf = -shear / 2`` (``shear`` is 1 while sheared, 0 during
the preparatory compression).

With Stokes drag only ``R_FU`` is diagonal and the solve is :func:`solve_drag_only`, per
particle inside the time-step kernel (the fast path). With lubrication
(:mod:`granflow.particles.lubrication`) ``R_FU`` is a sparse symmetric positive-definite matrix:
:class:`LubricatedSystem` assembles it (numba, sparsity pattern reused while the pair list is
unchanged) together with the top wall's vertical velocity as one more unknown of the same SPD
system (the Schur complement of appendix A, without forming it), and solves it with a sparse
Cholesky (CHOLMOD through scikit-sparse, symbolic analysis reused), a numba ``L D L^T`` on
3x3 blocks (:func:`~granflow.particles.sparse_linalg.block_ldl_numeric`, SciPy's ordering of
the block graph once per pattern; the fallback without scikit-sparse),
SciPy's SuperLU (fill-reducing permutation reused) or a block-Jacobi preconditioned conjugate
gradient warm-started from the last solution that falls back to a direct solve when it stalls.
By default the direct solvers also reuse their last numerical factorisation as the
preconditioner of a warm-started CG (the matrix changes little from one step to the next, so
a few iterations on the old factor cost less than a new factorisation) and refactorise only
when that CG needs more than ``refactor_iterations`` (default 6) iterations to a relative
residual of ``reuse_tol`` (its recurrence's; the true residual is accepted up to 10 times
that) (default 1e-6: the trajectories then differ from those of a 1e-12
solve by 1-2e-8 a after 0.02 strain, a few % of the difference between two step sizes, at
0.70-0.76 times the cost of 1e-9); a direct solve is accepted at a relative residual of
``check_tol`` (default 1e-8). The costs of these choices: ``benchmarks/README.md``
(``lubrication_solver.py``, ``implicit_springs.py``, ``solver_tolerance.py``).

Where the pieces are: the assembly of ``A x = b`` (the particle layout, the unknowns) in
:mod:`granflow.particles.assembly`; the CSR product, the ``L D L^T`` and the one conjugate
gradient in :mod:`granflow.particles.sparse_linalg`; the direct backends in
:mod:`granflow.particles.direct_solvers`; the time loop's solve, all in numba
(:func:`granflow.particles.lubricated_solve.solve_lubricated`: assembly, numba LDL, factor
reuse), in :mod:`granflow.particles.lubricated_solve`, its state built here
(:meth:`LubricatedSystem.numba_state`). This module: the drag-only solve and the object layer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numba import njit

from granflow.errors import SolverError
from granflow.particles.assembly import assemble_system, build_pattern, lubrication_pair_forces
from granflow.particles.direct_solvers import NumbaLDLSolver, block_ldl_setup, make_direct_solver
from granflow.particles.lubricated_solve import LUB_DTYPE, SolveState
from granflow.particles.lubrication import DELTA, FROZEN_CONTACT, GAP_CUTOFF
from granflow.particles.sparse_linalg import block_jacobi, csr_matvec, pcg, pcg_ldl
from granflow.particles.step_loop import record


@njit(cache=True)
def solve_drag_only(force, torque, pos, c_t, c_r, n_mobile, shear, vel, omega):
    """Diagonal resistance solve for the mobile disks.

    ``U_i = U_inf(y_i) + F_i / c_i`` and ``Omega_i = -shear/2 + T_i / c_rot,i``
    (``c_i = 6 pi a_i``, ``c_rot,i = 8 pi a_i^3`` for Stokes drag, units ``eta_f a``).

    Returns the largest non-affine speed ``max |U_i - U_inf(y_i)|`` (units ``gammadot a``).
    """
    vmax = 0.0
    for i in range(n_mobile):
        ux = force[i, 0] / c_t[i]
        uy = force[i, 1] / c_t[i]
        vel[i, 0] = shear * pos[i, 1] + ux
        vel[i, 1] = uy
        omega[i] = -0.5 * shear + torque[i] / c_r[i]
        sp = math.sqrt(ux * ux + uy * uy)
        if sp > vmax:
            vmax = sp
    return vmax


@dataclass
class SolveInfo:
    """What the last solve did: method used, CG iterations, relative residual, fallbacks."""

    method: str = ""
    iterations: int = 0
    residual: float = 0.0
    fallback: bool = False
    n_lubricated: int = 0
    stats: dict = field(
        default_factory=lambda: {"solves": 0, "fallbacks": 0, "patterns": 0, "factorisations": 0}
    )


class LubricatedSystem:
    """Resistance matrix of the lubricated monolayer and its solve (paper appendix A).

    Parameters
    ----------
    n_mobile, top_start, n_total : int
        The engine's layout (module docstring). ``top_start == n_total``: no top wall unknown.
    method : str
        ``"auto"`` (CHOLMOD if installed, else the numba LDL), ``"cholmod"``, ``"ldl"`` (the
        numba block ``L D L^T``), ``"ldl-scalar"`` (its scalar form, for comparisons),
        ``"superlu"``, ``"cholespy"``, or ``"cg"`` (block-Jacobi PCG, warm-started, with a
        direct fallback).
    reuse_factor, refactor_iterations, reuse_tol :
        Direct methods only: with ``reuse_factor`` a step first tries a conjugate gradient
        preconditioned by the last factorisation (of a slightly different matrix), warm-started
        from the last solution, to the relative residual ``reuse_tol`` (the true residual
        accepted up to ``10 reuse_tol``); when that needs more than
        ``refactor_iterations`` iterations (or fails) the matrix is factorised afresh.
    delta, gap_cutoff, continuous :
        Lubrication regularisation, cut-off reduced gap and cut-off continuity
        (:mod:`granflow.particles.lubrication`).
    contact_lub : float
        The squeeze gap function in contact used by :meth:`assemble` and :meth:`pair_forces`
        (:func:`granflow.particles.lubrication.contact_squeeze_function`, proportional to
        ``k_n``: set it again when the stiffness changes); negative (the default) for the
        lubrication frozen at zero gap. The numba solve of :meth:`numba_state` takes it as an
        argument instead (:func:`~granflow.particles.lubricated_solve.solve_lubricated`).
    cg_tol, cg_maxiter, cg_stall :
        CG relative-residual tolerance, iteration cap and stall window.
    check_tol : float
        A direct solve whose relative residual exceeds this raises :class:`SolverError`.
    """

    def __init__(
        self,
        n_mobile: int,
        top_start: int,
        n_total: int,
        *,
        method: str = "auto",
        delta: float = DELTA,
        gap_cutoff: float = GAP_CUTOFF,
        continuous: bool = True,
        contact_lub: float = FROZEN_CONTACT,
        cg_tol: float = 1e-10,
        cg_maxiter: int = 2000,
        cg_stall: int = 200,
        check_tol: float = 1e-8,
        reuse_factor: bool = True,
        refactor_iterations: int = 6,
        reuse_tol: float = 1e-6,
    ):
        if not (0 <= n_mobile <= top_start <= n_total):
            raise ValueError("need 0 <= n_mobile <= top_start <= n_total")
        self.n_mobile, self.top_start, self.n_total = n_mobile, top_start, n_total
        self.has_wall = top_start < n_total
        self.n = 3 * n_mobile + (1 if self.has_wall else 0)
        self.delta, self.gap_cutoff, self.continuous = float(delta), float(gap_cutoff), continuous
        self.contact_lub = float(contact_lub)
        self.method = method
        self.cg = method == "cg"
        self.direct = make_direct_solver("auto" if self.cg else method)
        self.cg_tol, self.cg_maxiter, self.cg_stall = cg_tol, cg_maxiter, cg_stall
        self.check_tol = check_tol
        self.reuse_factor = bool(reuse_factor) and not self.cg
        self.refactor_iterations, self.reuse_tol = int(refactor_iterations), float(reuse_tol)
        self._factored = False
        self._pairs = None
        self.data = np.zeros(0)
        self.rhs = np.zeros(self.n)
        self._x = np.zeros(self.n)
        self.info = SolveInfo()

    # -- pattern --------------------------------------------------------------------------
    def set_pairs(self, pairs: np.ndarray) -> bool:
        """Use this pair list; rebuild the pattern only if it changed. Returns True if rebuilt."""
        pairs = np.ascontiguousarray(pairs, dtype=np.int64)
        if self._pairs is not None and np.array_equal(pairs, self._pairs):
            return False
        lo, hi = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
        if np.any(lo == hi) or np.unique(lo * self.n_total + hi).shape[0] != pairs.shape[0]:
            raise ValueError("pairs must be distinct (i, j) with i != j, each pair listed once")
        self._pairs = pairs
        ind = build_pattern(self.n_mobile, self.top_start, self.n_total, pairs)
        self.indptr, self.indices, self.slots, self.diag_slots, self.wall_slot = ind
        self.data = np.zeros(self.indices.shape[0])
        self.direct.new_pattern(self.indptr, self.indices, self.n)
        self._factored = False
        self.info.stats["patterns"] += 1
        return True

    # -- assembly -------------------------------------------------------------------------
    def assemble(
        self,
        pos,
        radii,
        pairs,
        width,
        *,
        shear=1.0,
        u_top=0.0,
        drag_t=None,
        drag_r=None,
        force=None,
        torque=None,
        wall_force_y=0.0,
        kappa_lx=0.0,
    ) -> None:
        """Assemble ``A`` and ``b`` (engine units; see :func:`assemble_system`).

        ``drag_t``/``drag_r`` default to the Stokes drag ``6 pi a_i``/``8 pi a_i^3``;
        ``force``/``torque`` (given forces on the mobile disks) default to zero.
        """
        self.set_pairs(pairs)
        nm = self.n_mobile
        radii = np.ascontiguousarray(radii, dtype=float)
        if drag_t is None:
            drag_t = 6.0 * np.pi * radii[:nm]
        if drag_r is None:
            drag_r = 8.0 * np.pi * radii[:nm] ** 3
        if force is None:
            force = np.zeros((nm, 2))
        if torque is None:
            torque = np.zeros(nm)
        drag_t = np.ascontiguousarray(drag_t, dtype=float)
        drag_r = np.ascontiguousarray(drag_r, dtype=float)
        if not (np.all(drag_t > 0) and np.all(drag_r > 0) and kappa_lx >= 0):
            # with positive drags the matrix is SPD by construction (PSD pair blocks)
            raise SolverError(
                "resistance: drag coefficients must be positive and kappa*l_x >= 0, got "
                f"min drag {min(drag_t.min(initial=1.0), drag_r.min(initial=1.0)):.3g}, "
                f"kappa*l_x {kappa_lx:.3g}"
            )
        self.info.n_lubricated = assemble_system(
            np.ascontiguousarray(pos, dtype=float),
            radii,
            self._pairs,
            float(width),
            nm,
            self.top_start,
            float(shear),
            float(u_top),
            drag_t,
            drag_r,
            np.ascontiguousarray(force, dtype=float),
            np.ascontiguousarray(torque, dtype=float),
            float(wall_force_y),
            float(kappa_lx),
            self.delta,
            self.gap_cutoff,
            self.continuous,
            self.slots,
            self.diag_slots,
            self.wall_slot,
            self.data,
            self.rhs,
            self.contact_lub,
        )

    def pair_forces(self, pos, radii, width, u_na, v_y, *, shear=1.0, u_top=0.0):
        """Lubrication force on ``j`` ``(m, 2)`` and torques on ``(i, j)`` ``(m, 2)`` per pair.

        For the pair list of the last :meth:`assemble`, given the solved velocities
        (see :func:`lubrication_pair_forces`).
        """
        m = self._pairs.shape[0]
        fpair, tpair = np.zeros((m, 2)), np.zeros((m, 2))
        lubrication_pair_forces(
            np.ascontiguousarray(pos, dtype=float),
            np.ascontiguousarray(radii, dtype=float),
            self._pairs,
            float(width),
            self.n_mobile,
            self.top_start,
            float(shear),
            float(u_top),
            np.ascontiguousarray(u_na, dtype=float),
            float(v_y),
            self.delta,
            self.gap_cutoff,
            self.continuous,
            fpair,
            tpair,
            self.contact_lub,
        )
        return fpair, tpair

    def numba_state(self, pairs=None) -> SolveState:
        """The arrays :func:`~granflow.particles.lubricated_solve.solve_lubricated` needs, for
        ``pairs`` (or the current pair list).

        Build it again after every pair-list rebuild (cost: the pattern, its 3x3 block graph,
        SuperLU's ordering of a surrogate SPD matrix with the block graph's pattern, and the
        block elimination tree: :func:`~granflow.particles.direct_solvers.block_ldl_setup`).
        Its ``prm`` is the parameter record (:data:`LUB_DTYPE`), where ``solve_lubricated``
        also counts iterations and factorisations.
        """
        if pairs is not None:
            self.set_pairs(pairs)
        n = self.n
        f = block_ldl_setup(self.indptr, self.indices, n)
        prm = record(
            LUB_DTYPE,
            delta=self.delta,
            cutoff=self.gap_cutoff,
            continuous=bool(self.continuous),
            reuse=self.reuse_factor,
            reuse_tol=self.reuse_tol,
            refactor_iterations=self.refactor_iterations,
            wall_slot=self.wall_slot,
            check_tol=self.check_tol,
        )
        return SolveState(
            self.indptr,
            self.indices,
            self.slots,
            self.diag_slots,
            *f,
            np.zeros(self.indices.shape[0]),
            np.zeros(n),
            np.zeros(n),
            prm,
        )

    def matrix(self) -> sp.csr_matrix:
        """The assembled matrix ``A`` as a SciPy CSR matrix (a copy)."""
        return sp.csr_matrix((self.data.copy(), self.indices, self.indptr), shape=(self.n, self.n))

    # -- solve ----------------------------------------------------------------------------
    def _direct(self):
        self._factored = False
        self.direct.factor(self.data)
        self.info.stats["factorisations"] += 1
        self._factored = True
        x = self.direct.solve(self.rhs)
        res = self._residual(x)
        if not res <= self.check_tol:
            raise SolverError(
                f"resistance solve ({self.direct.name}) failed: relative residual {res:.3g} "
                f"> {self.check_tol:.3g} (matrix not SPD or singular)"
            )
        return x, res

    def _stale_pcg(self, x0):
        """CG preconditioned by the last factorisation; ``(x, it, res)`` or None on failure."""
        b = self.rhs
        bn = float(np.linalg.norm(b))
        if bn == 0.0:
            return np.zeros(self.n), 0, 0.0
        q = np.empty(self.n)
        x = np.array(x0, dtype=float)
        csr_matvec(self.indptr, self.indices, self.data, x, q)
        r = b - q
        target = self.reuse_tol * bn
        z = self.direct.solve(r)
        d = z.copy()
        rz = float(r @ z)
        it = 0
        while float(np.linalg.norm(r)) > target:
            if it >= self.refactor_iterations:
                return None
            csr_matvec(self.indptr, self.indices, self.data, d, q)
            dq = float(d @ q)
            if not (dq > 0.0 and np.isfinite(dq)):
                return None
            alpha = rz / dq
            x += alpha * d
            r -= alpha * q
            z = self.direct.solve(r)
            rz_new = float(r @ z)
            d *= rz_new / rz
            d += z
            rz = rz_new
            it += 1
        res = self._residual(x)
        if not res <= 10.0 * self.reuse_tol:
            return None
        return x, it, res

    def _stale_pcg_ldl(self, x0):
        """As :meth:`_stale_pcg`, all in numba (:func:`pcg_ldl`)."""
        f = self.direct.f
        x = np.array(x0, dtype=float)
        status, it, res = pcg_ldl(
            self.indptr,
            self.indices,
            self.data,
            self.rhs,
            x,
            f.lp,
            f.li,
            f.lx,
            f.dfac,
            f.perm,
            self.reuse_tol,
            self.refactor_iterations,
        )
        return (x, it, res) if status == 0 else None

    def _residual(self, x):
        q = np.empty(self.n)
        csr_matvec(self.indptr, self.indices, self.data, x, q)
        bn = np.linalg.norm(self.rhs)
        if bn == 0.0:
            return float(np.linalg.norm(q))
        return float(np.linalg.norm(self.rhs - q) / bn)

    def solve(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Solve the assembled system. Returns ``(U' (N, 3), v_y)``.

        ``U'`` are the non-affine velocities ``(u_x - shear y, u_y, omega + shear/2)``; ``v_y``
        the top wall's vertical velocity (0 without a top wall). CG starts from ``x0`` if given,
        else from the last solution. Raises :class:`SolverError` when no solver reaches the
        requested accuracy (never returns a wrong velocity silently).
        """
        if not np.all(np.isfinite(self.data)) or not np.all(np.isfinite(self.rhs)):
            raise SolverError("resistance system has non-finite entries (check positions/forces)")
        info = self.info
        info.fallback = False
        info.iterations = 0
        info.stats["solves"] += 1
        if self.cg:
            x = np.array(x0 if x0 is not None else self._x, dtype=float)
            inv_blocks = np.empty((self.n_mobile, 9))
            inv_wall = np.zeros(1)
            spd = block_jacobi(
                self.data, self.diag_slots, self.wall_slot, self.n, inv_blocks, inv_wall
            )
            status = 3
            if spd:
                status, it, res = pcg(
                    self.indptr,
                    self.indices,
                    self.data,
                    self.rhs,
                    x,
                    inv_blocks,
                    inv_wall,
                    self.cg_tol,
                    self.cg_maxiter,
                    self.cg_stall,
                )
                info.iterations = it
            if status == 0:
                info.method, info.residual = "cg", res
            else:
                info.fallback = True
                info.stats["fallbacks"] += 1
                x, info.residual = self._direct()
                info.method = f"cg->{self.direct.name}"
        else:
            out = None
            if self.reuse_factor and self._factored:
                x_start = x0 if x0 is not None else self._x
                if isinstance(self.direct, NumbaLDLSolver):
                    out = self._stale_pcg_ldl(x_start)
                else:
                    out = self._stale_pcg(x_start)
            if out is not None:
                x, info.iterations, info.residual = out
                info.method = f"{self.direct.name}+stale-pcg"
            else:
                x, info.residual = self._direct()
                info.method = self.direct.name
        self._x = x
        u = x[: 3 * self.n_mobile].reshape(self.n_mobile, 3)
        vy = float(x[-1]) if self.has_wall else 0.0
        return u, vy
