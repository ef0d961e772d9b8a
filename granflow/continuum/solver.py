"""The continuum solver: a semi-explicit index-1 DAE on the Lagrangian grid, variable-step BDF.

Model (engine units, physics.md). On the particle-content grid of
:mod:`granflow.continuum.grid` the unknowns per cell are ``v_i = 1/phi_i`` and ``q_i = ln P_i``
(``P`` spans 1 to 1e6 and more; ``q`` keeps it positive and makes Newton steps relative). The
particle mass balance is ``dv_i/dstrain = f_i(v, q) = (u_{i+1/2} - u_{i-1/2})/dz`` with Darcy
face velocities (:mod:`granflow.continuum.kernels`), and the closure of the scene, any
registered :class:`~granflow.laws.closures.Closure`, is used through its implicit residual only:
``F(phi_i, phidot_i, P_i) = 0`` with the material rate ``phidot_i = -phi_i^2 f_i(v, q)``
substituted. That makes the system a semi-explicit index-1 DAE ``v' = f(v, q)``,
``0 = G(v, q)``: for a rate closure (Darcy–Reynolds) ``G = 0`` is, at fixed ``v``, the
instantaneous elliptic problem for the pressure, for the algebraic steady-state closure it is
local and the model reduces to a nonlinear diffusion of ``phi``. A plugin closure (say a
``gamma0(phi)``) needs no change here.

Time integration: variable-step, variable-coefficient BDF of order ``k = 1 .. max_order``
(default 5) with order selection as in CVODE and scipy's BDF: backward Euler for the first
step after the start and after every jump of ``J_ext``; after ``k + 1`` steps at order ``k``
the local errors that the orders ``k - 1`` and ``k + 1`` would have made are estimated from
the predictors through the last ``k`` and ``k + 2`` points, and the order allowing the largest
next step is taken (ties go to the lower order, so differences at round-off level keep it
low); a Newton failure lowers the order by one, a failed error test when the order ``k - 1``
allows the larger retry (:func:`granflow.continuum.stepper.next_step`,
:func:`~granflow.continuum.stepper.retry_step`; :func:`~granflow.continuum.stepper.bdf_setup`
gives the coefficients for arbitrary step sequences). Why BDF: it treats the constraint
exactly like the ODE part (``G = 0`` is imposed at every step, so the state stays consistent;
BDF is the classical integrator of index-1 DAEs); it is stiffly decaying, which the stiff
diffusion of the steady-state model needs (BDF2 is A-stable, BDF3-5 A(86, 73, 51
deg)-stable: enough here, the linearised operator is a diffusion with a real spectrum); and
it costs one Newton solve per step, where an ESDIRK/TR-BDF2 or Radau method
of the same order would cost two to three. Its drawbacks are handled explicitly: the step
ratio is bounded by 2 at order <= 2, 1.5, 1.25 and 1.12 at orders 3, 4, 5 (variable-step
zero stability; the safety factor of the step proposal is 0.8 and 0.7 at orders 4 and 5, which
keeps the rejected steps of stiff transients rare), steps approaching a landing strain are
shortened by at most a factor 2 in one go, and the method restarts at every jump.
The local error is estimated by the difference between the
corrector and the predictor through the last ``k + 1`` points,
``LTE ~ c (y - y_pred) / (t_{n+1} - t_{n-k})`` with ``c`` the coefficient of ``f`` in the BDF
formula (constant steps, ``k = 2``: ``2/9 (y - y_pred)``, the classical BDF2 constant), on
``v`` and on ``q`` (an absolute error in ``q`` is a relative error in ``P``), in a weighted RMS
norm with ``rtol`` and ``atol``. With ``engine.fixed_step`` the backward-Euler start step
limits the global order to 2 whatever ``max_order`` (convergence studies: ``max_order = 2``).

Newton: exact Jacobian from the kernels' analytic flux derivatives and the closure's
``partials``, 2x2 block tridiagonal (interleaved ``(v_i, q_i)``; a banded matrix with bandwidth
3), solved by a numba block-Thomas algorithm (falling back to LAPACK's pivoting
``solve_banded`` if a pivot block is singular). The update is damped so that ``|dq| <= 2`` and
``v`` stays positive; Newton stops when its update is below ``newton_tol`` in the error
norm, or after one iteration when the quadratic convergence measured at a recent step predicts
that (:func:`granflow.continuum.stepper.newton_accepts`); a step whose Newton iteration does
not converge in ``max_newton`` iterations, diverges or leaves the admissible states is cut
by 4. After convergence ``v`` is set
to ``psi + c f(v, q)`` exactly, so that ``H = sum v dz`` follows the same BDF formula as
the integrated top-wall velocity to round-off.

Consistent initialisation (strain 0+ and after every jump): ``v`` is continuous, ``q`` solves
``G(v, q) = 0`` by Newton with a backtracking line search on ``|G|`` from the linearised (cosh)
profile, or for a jammed start from a parabolic profile; if that fails, by continuation in the
particle content (``Z s``, ``s`` from 1e-4 up to 1, where a uniform ``P = P_ext`` is exact at
``s -> 0``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from granflow.continuum import kernels, stepper
from granflow.continuum.grid import LagrangianGrid
from granflow.continuum.options import ContinuumOptions
from granflow.errors import SceneError, SolverError
from granflow.laws.closures import DarcyReynolds, SteadyState
from granflow.laws.rheology import PowerLaw
from granflow.runs.hooks import SERIES, Hook, Hooks, ProfileRecord, RunInfo
from granflow.solvers import Solver

#: engine-specific series written beside :data:`granflow.runs.hooks.SERIES`
EXTRA_SERIES = (
    "step",
    "steps",
    "rejected_steps",
    "newton_iterations",
    "bdf_order",
    "H_wall_over_a",
    "solver_seconds",
)
EXTRA_UNITS = {
    "step": "dimensionless",
    "steps": "1",
    "rejected_steps": "1",
    "newton_iterations": "1",
    "bdf_order": "1",
    "H_wall_over_a": "dimensionless",
    "solver_seconds": "s",
}

#: landing strains per call of the numba loop (records are emitted after each call)
CHUNK = 64

#: one touching layer of mean-size wall disks per unit length (``kappa = "auto"`` -> 3 pi)
WALL_PARTICLES_PER_LENGTH = 0.5


class _NewtonFailure(Exception):
    pass


class ContinuumEngine:
    """The state and the numerical machinery of one continuum run (the object layer around
    :mod:`granflow.continuum.kernels`).

    Parameters
    ----------
    scene : Scene
        A resolved scene with a ``[layer]`` section.
    cells : int, optional
        Overrides ``engine.cells``.
    options : ContinuumOptions, optional
        Overrides the scene's ``[engine]`` options.
    """

    def __init__(self, scene, cells: int | None = None, options: ContinuumOptions | None = None):
        ContinuumSolver.check_scene(scene)
        opts = options if options is not None else scene.engine.options
        if not isinstance(opts, ContinuumOptions):
            opts = ContinuumOptions()
        self.options = opts
        self.scene = scene
        self.closure = scene.closure
        self.rheology = scene.rheology
        self.drag = scene.drag
        self.kappa = float(scene.walls.top.resolve(WALL_PARTICLES_PER_LENGTH).kappa_value)
        self.schedule = scene.protocol.schedule
        self.phi_i = float(scene.phi_initial)
        n = int(cells if cells is not None else opts.cells)
        if n < 4:
            raise SceneError("engine.cells", "an integer number of cells >= 4", n)
        self.grid = LagrangianGrid.from_layer(self.phi_i, scene.layer.height_over_a, n)
        self.n = n
        self.dz = self.grid.dz
        self.z = self.grid.z_centres
        # work arrays of the kernels
        self.f = np.zeros(n)
        self.bands = tuple(np.zeros(n) for _ in range(6))
        self.A = np.zeros((n, 2, 2))
        self.B = np.zeros((n, 2, 2))
        self.C = np.zeros((n, 2, 2))
        self.r = np.zeros((n, 2))
        self.x = np.zeros((n, 2))
        self._ta = np.zeros(n)
        self._tb = np.zeros(n)
        self._tc = np.zeros(n)
        self._tx = np.zeros(n)
        self._const_drag = bool(self.drag.is_constant)
        if self._const_drag:
            R = float(np.asarray(self.drag.resistance(np.array([self.phi_i])))[0])
            self._m = np.full(n, 1.0 / R)
            self._dm = np.zeros(n)
        self.newton_iterations = 0
        self.banded_fallbacks = 0
        self._newton_memory = np.array([-1.0, 0.0])

    # ------------------------------------------------------------------ local laws
    def mobility(self, v):
        """``m = 1/R(phi)`` and ``dm/dv`` per cell."""
        if self._const_drag:
            return self._m, self._dm
        phi = 1.0 / v
        R = self._vec(self.drag.resistance(phi))
        dR = self._vec(self.drag.dresistance_dphi(phi))
        return 1.0 / R, dR * phi * phi / (R * R)

    def _vec(self, a):
        a = np.asarray(a, dtype=float)
        if a.shape != (self.n,):
            a = np.broadcast_to(a, (self.n,))
        return np.ascontiguousarray(a)

    def closure_terms(self, v, q, f):
        """``F`` and its partials at ``phi = 1/v``, ``phidot = -phi^2 f``, ``P = e^q``.

        Floating-point errors of a wild Newton iterate give non-finite values here (not an
        exception); the callers treat them as a failed iteration.
        """
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            phi = 1.0 / v
            pd = -phi * phi * f
            P = np.exp(q)
            F = self._vec(self.closure.residual(phi, pd, P, self.rheology))
            Fphi, Fdot, FP = self.closure.partials(phi, pd, P, self.rheology)
        return F, self._vec(Fphi), self._vec(Fdot), self._vec(FP)

    def flux(self, v, q, Pext, dz=None):
        m, dm = self.mobility(v)
        return kernels.flux_divergence(
            v, q, m, dm, self.dz if dz is None else dz, Pext, self.kappa, self.f, *self.bands
        )

    # ------------------------------------------------------------------ constraint solve
    def _constraint_newton(self, v, q, Pext, dz, max_iter=60):
        """Newton with line search on ``G(v, q) = 0`` for ``q`` at fixed ``v``; None if it fails."""
        q = q.copy()
        fqL, fqD, fqU = self.bands[3:]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            self.flux(v, q, Pext, dz)
            F, _, Fdot, FP = self.closure_terms(v, q, self.f)
            g = float(np.linalg.norm(F))
            for _ in range(max_iter):
                if not np.isfinite(g):
                    return None
                if g < 1e-15 * math.sqrt(self.n):
                    return q
                P = np.exp(q)
                kernels.constraint_bands(
                    v, Fdot, FP, P, fqL, fqD, fqU, self._ta, self._tb, self._tc
                )
                if not kernels.thomas(self._ta, self._tb, self._tc, F, self._tx):
                    return None
                dq = -self._tx
                big = float(np.max(np.abs(dq)))
                if big < 1e-10:  # converged: a relative change of P below 1e-10
                    return q + dq
                if big > 3.0:
                    dq = dq * (3.0 / big)
                    big = 3.0
                alpha = 1.0
                for _ls in range(40):
                    qt = q + alpha * dq
                    self.flux(v, qt, Pext, dz)
                    Ft, _, Fdot_t, FP_t = self.closure_terms(v, qt, self.f)
                    gt = float(np.linalg.norm(Ft))
                    if np.isfinite(gt) and gt <= (1.0 - 1e-4 * alpha) * g:
                        break
                    alpha *= 0.5
                else:
                    return None
                q, F, Fdot, FP = qt, Ft, Fdot_t, FP_t
                g = gt
        return None

    def _guess_q(self, v, q_prev, P_prev_ext, Pext, jammed):
        """Initial guess of ``q`` after the imposed pressure changes from ``P_prev_ext`` to
        ``Pext``: the linearised (cosh) profile, or for a jammed start a parabola."""
        if not self.closure.uses_rate and q_prev is not None:
            return q_prev.copy()  # an algebraic closure does not feel P_ext: q stays
        Z = self.grid.Z
        top = self.n - 1
        phi_t = 1.0 / v[top]
        R = 1.0 / float(self.mobility(v)[0][top])
        if jammed:
            # P = P_b + k z^2/2 with the curvature k = R phidot/phi^2 of the local rate
            # phidot = -F(phi, 0, P_b)/F_dot that the closure asks for at P = P_b
            def k_of(Pb):
                one = np.array([phi_t])
                F = self.closure.residual(one, np.zeros(1), np.array([Pb]), self.rheology)
                _, Fd, _ = self.closure.partials(one, np.zeros(1), np.array([Pb]), self.rheology)
                rate = -float(np.asarray(F).ravel()[0]) / float(np.asarray(Fd).ravel()[0])
                return R * rate / phi_t**2

            span = 0.5 * Z * Z + self.kappa * Z / R
            lo, hi = math.log(Pext), math.log(Pext) + 60.0
            for _ in range(100):
                mid = 0.5 * (lo + hi)
                Pb = math.exp(mid)
                if Pb + k_of(Pb) * span > Pext:
                    hi = mid
                else:
                    lo = mid
            Pb = math.exp(hi)
            P = Pb + k_of(Pb) * 0.5 * self.z**2
            return np.log(np.maximum(P, Pext))
        P_t = math.exp(q_prev[top])
        one = np.array([phi_t])
        _, Fd, FP = self.closure.partials(one, np.zeros(1), np.array([P_t]), self.rheology)
        Fd = float(np.asarray(Fd).ravel()[0])
        FP = float(np.asarray(FP).ravel()[0])
        lam2 = -FP * R / (Fd * phi_t**2) if Fd != 0 else math.inf
        dq = math.log(Pext / P_prev_ext)
        if not (np.isfinite(lam2) and lam2 > 0):
            return q_prev + dq
        lam = math.sqrt(lam2)
        # cosh(lam z)/(cosh(lam Z) + kappa lam/R sinh(lam Z)), without overflow
        e2Z = math.exp(-2.0 * lam * Z)
        w = (
            np.exp(lam * (self.z - Z))
            * (1.0 + np.exp(-2.0 * lam * self.z))
            / (1.0 + e2Z + self.kappa * lam / R * (1.0 - e2Z))
        )
        return q_prev + dq * w

    def consistent_q(self, v, q_prev, P_prev_ext, Pext, jammed=False):
        """``q`` with ``G(v, q) = 0`` at the imposed pressure ``Pext`` (the strain-0+ pressure
        of a rate closure; for an algebraic closure the local inverse of the steady law).

        Raises
        ------
        SolverError
            If neither Newton from the guess nor the continuation converges.
        """
        guess = self._guess_q(v, q_prev, P_prev_ext, Pext, jammed)
        q = self._constraint_newton(v, guess, Pext, self.dz)
        if q is not None:
            return q
        # continuation in the particle content: at s -> 0 the uniform P = Pext is exact
        s, ds_log = 1e-4, math.log(10.0)
        q = self._constraint_newton(v, np.full(self.n, math.log(Pext)), Pext, self.dz * s)
        if q is None:
            raise SolverError(
                f"continuum solver: no consistent initial pressure at J_ext = {1 / Pext:.3g} "
                "(Newton failed even for a thin layer)"
            )
        while s < 1.0:
            s_try = min(1.0, s * math.exp(ds_log))
            q_try = self._constraint_newton(v, q, Pext, self.dz * s_try)
            if q_try is None:
                ds_log *= 0.5
                if ds_log < 1e-4:
                    raise SolverError(
                        f"continuum solver: no consistent initial pressure at "
                        f"J_ext = {1 / Pext:.3g} (continuation in the layer depth stalled at "
                        f"{s:.3g} of the depth); try more engine.cells"
                    )
                continue
            s, q = s_try, q_try
            ds_log = min(ds_log * 2.0, math.log(10.0))
        return q

    # ------------------------------------------------------------------ one implicit step
    def newton(self, v, q, psi, c, Pext, ns=None, iw=None):
        """Solve ``v - psi - c f(v, q) = 0, G(v, q) = 0`` from the predictor ``(v, q)``.

        Returns ``(v, q, u_top, iterations)``; raises :class:`_NewtonFailure`.
        """
        o = self.options
        if iw is None:  # error weights of the starting state
            iw = 1.0 / (o.atol + o.rtol * np.abs(v))
        v = v.copy()
        q = q.copy()
        prev = math.inf
        for it in range(1, o.max_newton + 1):
            self.newton_iterations += 1
            m, dm = self.mobility(v)
            kernels.flux_divergence(v, q, m, dm, self.dz, Pext, self.kappa, self.f, *self.bands)
            F, Fphi, Fdot, FP = self.closure_terms(v, q, self.f)
            if not (np.all(np.isfinite(F)) and np.all(np.isfinite(FP))):
                raise _NewtonFailure("the closure is not finite at a Newton iterate")
            kernels.assemble_step(
                v, q, psi, c, self.f, *self.bands, F, Fphi, Fdot, FP, self.A, self.B, self.C, self.r
            )
            if not kernels.block_thomas(self.A, self.B, self.C, self.r, self.x):
                self.banded_fallbacks += 1
                ab = kernels.blocks_to_banded(self.A, self.B, self.C)
                try:
                    sol = scipy.linalg.solve_banded((3, 3), ab, self.r.ravel())
                except (np.linalg.LinAlgError, ValueError):
                    raise _NewtonFailure("singular Jacobian") from None
                if not np.all(np.isfinite(sol)):
                    raise _NewtonFailure("singular Jacobian")
                self.x[:] = sol.reshape(self.n, 2)
            dv = -self.x[:, 0]
            dq = -self.x[:, 1]
            s = 1.0
            big = float(np.max(np.abs(dq)))
            if big > 2.0:
                s = 2.0 / big
            neg = dv < -0.5 * v
            if np.any(neg):
                s = min(s, float(np.min(-0.5 * v[neg] / dv[neg])))
            v += s * dv
            q += s * dq
            nrm = s * kernels.rms_weighted(dv, dq, iw, 1.0 / (o.atol + o.rtol))
            if not math.isfinite(nrm):
                raise _NewtonFailure("non-finite Newton update")
            if ns is None:
                ns = np.array([-1.0, 0.0])
            if stepper.newton_accepts(ns, it, nrm, prev, s, o.newton_tol):
                m, dm = self.mobility(v)
                ut = kernels.flux_divergence(
                    v, q, m, dm, self.dz, Pext, self.kappa, self.f, *self.bands
                )
                v = psi + c * self.f
                if np.any(v <= 0):
                    raise _NewtonFailure("negative volume per particle")
                return v, q, ut, it
            if it >= 3 and nrm > prev:
                raise _NewtonFailure("Newton iteration diverging")
            prev = nrm if s == 1.0 else math.inf
        raise _NewtonFailure(f"no convergence in {o.max_newton} Newton iterations")

    # ------------------------------------------------------------------ observables
    def observables(self, strain, v, q, J_ext):
        """The :data:`~granflow.runs.hooks.SERIES` record of a state."""
        P = np.exp(q)
        H = self.grid.height(v)
        with np.errstate(divide="ignore"):
            mu = np.asarray(self.rheology.mu(1.0 / P), dtype=float)
        return {
            "strain": float(strain),
            "J_ext": float(J_ext),
            "H_over_a": H,
            "phi_mean": self.grid.Z / H,
            "Pp_bottom_over_Pext": self.grid.bottom_value(P) * J_ext,
            "Pp_mean_over_Pext": self.grid.depth_average(P, v) * J_ext,
            "tau_mean_over_Pext": self.grid.depth_average(mu * P, v) * J_ext,
        }

    def initial(self):
        """``(v, q)`` just after the step (strain 0+)."""
        J_i = self.schedule.J_initial
        J0 = self.schedule(0.0)
        v = np.full(self.n, 1.0 / self.phi_i)
        if J_i > 0:
            q_before = np.full(self.n, math.log(1.0 / J_i))
            q = self.consistent_q(v, q_before, 1.0 / J_i, 1.0 / J0)
        else:
            q = self.consistent_q(v, None, None, 1.0 / J0, jammed=True)
        return v, q

    # ------------------------------------------------------------------ the run
    def run(self, hooks: Hook):
        """Advance from strain 0+ to the final strain, calling ``hooks`` at record points."""
        o = self.options
        proto = self.scene.protocol
        sched = self.schedule
        final = float(proto.strain)
        t_wall = time.perf_counter()
        hooks.start(
            RunInfo(
                solver=ContinuumSolver.name,
                scene=self.scene.to_dict(),
                profile_length=self.n,
                extra_series=EXTRA_SERIES,
                profile_strains=tuple(float(s) for s in proto.record_profiles_at),
                extra_units=dict(EXTRA_UNITS),
            )
        )
        records = proto.record_strains()  # the same record grid as every engine
        profiles = {float(s) for s in proto.record_profiles_at}
        jumps = {float(s) for s in sched.jumps() if 0 < s < final}
        # log-spaced record strains snap onto a profile strain, a jump or the end within 1e-9
        exact = sorted(profiles | jumps | {final} | {float(s) for s in sched.kinks()})
        ex = np.asarray(exact)
        rec = np.asarray(records)
        j = (
            np.clip(np.searchsorted(ex, rec), 1, ex.size - 1)
            if ex.size > 1
            else np.zeros(rec.size, dtype=int)
        )
        snapped = set(rec.tolist())
        for jj in (j - 1, j):
            near = np.abs(ex[jj] - rec) <= 1e-9 * np.maximum(ex[jj], rec)
            snapped -= set(rec[near].tolist())
            snapped |= set(ex[jj][near].tolist())
        records = snapped | profiles | {final}
        targets = sorted((records | set(exact)) - {0.0})
        targets = [s for s in targets if 0 < s <= final]

        # accepted, rejected, Newton iterations, BDF order of the last accepted step
        counters = np.zeros(4, dtype=np.int64)
        n = self.n
        rows = o.max_order + 1
        hv, hq = np.zeros((rows, n)), np.zeros((rows, n))
        hW, ht = np.zeros(rows), np.zeros(rows)
        ostate = np.array([1, 0], dtype=np.int64)  # order selection: [order, steps at it]

        def restart(v, q, W, J):
            hv[0], hq[0], hW[0] = v, q, W
            ostate[:] = (1, 0)
            ht[:] = 0.0
            ht[0] = t
            h0 = o.fixed_step if o.fixed_step is not None else o.first_step
            return self._rate(v, q, 1.0 / J), h0

        v, q = self.initial()
        W = self.grid.height(v)
        J0 = sched(0.0)
        self._emit(
            hooks,
            t_wall,
            [0.0],
            v[None],
            q[None],
            [W],
            [J0],
            [0.0],
            counters[None],
            records,
            profiles,
        )
        t = 0.0
        f_n, h = restart(v, q, W, J0)
        nh = 1
        jit = self.jit_law()
        targets = np.asarray(targets, dtype=float)
        lo = np.concatenate([[0.0], targets[:-1]])
        la, lb = _log_J_coefficients(sched, lo, targets)
        is_jump = np.array([s in jumps for s in targets], dtype=bool)
        opts = (
            o.rtol,
            o.atol,
            o.newton_tol,
            o.max_newton,
            o.fixed_step or 0.0,
            o.max_step or 0.0,
            o.max_order,
        )
        k0 = 0
        while k0 < targets.size:
            # a chunk ends at a jump (re-initialised in Python) or after CHUNK targets
            k1 = min(k0 + CHUNK, targets.size)
            jj = np.flatnonzero(is_jump[k0:k1])
            if jj.size:
                k1 = k0 + int(jj[0]) + 1
            m_ = k1 - k0
            out_v, out_q = np.empty((m_, n)), np.empty((m_, n))
            out_W, out_h = np.empty(m_), np.empty(m_)
            out_c = np.empty((m_, 4), dtype=np.int64)
            args = (t, targets[k0:k1], la[k0:k1], lb[k0:k1], h, hv, hq, hW, ht, nh, f_n)
            if jit is not None:
                m, dm = self.mobility(hv[0])
                status, done, t_r, h, nh = stepper.advance_targets(
                    *args, self.dz, self.kappa, m, dm, jit, opts, counters,
                    out_v, out_q, out_W, out_h, out_c, ostate,
                )  # fmt: skip
            else:
                status, done, t_r, h, nh = self._advance_targets(
                    *args, counters, out_v, out_q, out_W, out_h, out_c, ostate
                )
            ts = targets[k0 : k0 + done]
            Js = np.exp(la[k0 : k0 + done] + lb[k0 : k0 + done] * ts)
            if status != stepper.REACHED:
                self._emit(
                    hooks, t_wall, ts, out_v, out_q, out_W, Js, out_h, out_c, records, profiles
                )
                raise SolverError(_failure_message(status, t_r, h, o))
            t = float(targets[k1 - 1])
            if is_jump[k1 - 1]:
                v, q, W = out_v[-1].copy(), out_q[-1].copy(), float(out_W[-1])
                J_after = sched(t)
                if self.closure.uses_rate:
                    q = self.consistent_q(v, q, 1.0 / Js[-1], 1.0 / J_after)
                out_q[-1] = q
                Js[-1] = J_after
                f_n, h = restart(v, q, W, J_after)
                nh = 1
            self._emit(hooks, t_wall, ts, out_v, out_q, out_W, Js, out_h, out_c, records, profiles)
            k0 = k1
        self.steps, self.rejected = int(counters[0]), int(counters[1])
        self.newton_iterations += int(counters[2])

    def _emit(self, hooks, t_wall, ts, vs, qs, Ws, Js, hs, cs, records, profiles):
        """Series records and profiles for the landed strains ``ts`` (states ``vs, qs``)."""
        keep = [k for k, t in enumerate(ts) if t in records or t == 0.0 or t in profiles]
        if not keep:
            return
        vs = np.asarray(vs)[keep]
        P = np.exp(np.asarray(qs)[keep])
        dz = self.dz
        vsum = vs.sum(axis=1)
        with np.errstate(divide="ignore"):
            mu = np.asarray(self.rheology.mu(1.0 / P), dtype=float)
        P_mean = np.einsum("ij,ij->i", P, vs) / vsum
        tau_mean = np.einsum("ij,ij->i", mu * P, vs) / vsum
        P0 = (9.0 * P[:, 0] - P[:, 1]) / 8.0
        J = np.asarray(Js, dtype=float)[keep]
        H = vsum * dz
        c = np.asarray(cs, dtype=float)[keep]
        seconds = time.perf_counter() - t_wall
        columns = zip(
            np.asarray(ts, dtype=float)[keep].tolist(),
            J.tolist(),
            H.tolist(),
            (self.grid.Z / H).tolist(),
            (P0 * J).tolist(),
            (P_mean * J).tolist(),
            (tau_mean * J).tolist(),
            np.asarray(hs, dtype=float)[keep].tolist(),
            c[:, 0].tolist(),
            c[:, 1].tolist(),
            (c[:, 2] + self.newton_iterations).tolist(),
            c[:, 3].tolist(),
            np.asarray(Ws, dtype=float)[keep].tolist(),
            strict=True,
        )
        names = (*SERIES, *EXTRA_SERIES[:-1])
        for j, row in enumerate(columns):
            t = row[0]
            if t in records or t == 0.0:
                rec = dict(zip(names, row, strict=True))
                rec["solver_seconds"] = seconds
                hooks.record(rec)
            if t in profiles:
                J = row[1]
                hooks.profile(ProfileRecord(t, self.grid.y_centres(vs[j]), 1.0 / vs[j], P[j] * J))

    def _advance_targets(
        self, t, targets, la, lb, h, hv, hq, hW, ht, nh, f_n, counters, ov, oq, oW, oh, oc, ostate
    ):
        """The Python path of :func:`granflow.continuum.stepper.advance_targets`."""
        done, last_h = 0, 0.0
        self._newton_memory = np.array([-1.0, 0.0])  # per chunk, as in the numba path
        for k in range(targets.size):
            status, t, h, nh, lh = self._advance(
                t, float(targets[k]), h, hv, hq, hW, ht, nh, f_n, la[k], lb[k], counters, ostate
            )
            if status != stepper.REACHED:
                return status, done, t, h, nh
            t = float(targets[k])
            if lh > 0:
                last_h = lh
            ov[k], oq[k], oW[k], oh[k], oc[k] = hv[0], hq[0], hW[0], last_h, counters
            done += 1
        return stepper.REACHED, done, t, h, nh

    def jit_law(self):
        """The numba law tuple of :mod:`granflow.continuum.stepper` if the scene's laws have
        kernels there (built-in closures, power law, constant drag) and ``engine.jit`` is on;
        else None (the generic Python path)."""
        if not self.options.jit or not self._const_drag:
            return None
        rh = self.rheology
        if type(rh) is not PowerLaw:
            return None
        if type(self.closure) is SteadyState:
            return (stepper.STEADY_STATE, 0.0, rh.phi_c, rh.K, rh.beta)
        if type(self.closure) is DarcyReynolds:
            return (stepper.DARCY_REYNOLDS, float(self.closure.gamma0), rh.phi_c, rh.K, rh.beta)
        return None

    def _rate(self, v, q, Pext):
        self.flux(v, q, Pext)
        return self.f.copy()

    def _advance(self, t, target, h, hv, hq, hW, ht, nh, f_n, logJ_a, logJ_b, counters, ostate):
        """The Python path of :func:`granflow.continuum.stepper.advance` (same algorithm, the
        closure called through its Python methods)."""
        o = self.options
        adaptive = o.fixed_step is None
        h_min = 1e-14
        last_h = 0.0
        rows = hv.shape[0]
        cpsi, cpred = np.empty(rows), np.empty(rows)
        ns = self._newton_memory
        while t < target:
            rem = target - t
            if o.max_step is not None:
                h = min(h, o.max_step)
            if rem <= h * (1.0 + 1e-9):
                h_try, t_new = rem, target
            elif adaptive and rem < 2.0 * h:
                h_try = 0.5 * rem
                t_new = t + h_try
            else:
                h_try, t_new = h, t + h
            Pext = math.exp(-(logJ_a + logJ_b * t_new))
            order = int(ostate[0]) if adaptive else o.max_order
            k, c, mp, e = stepper.bdf_setup(ht, nh, t_new, order, cpsi, cpred)
            psi = cpsi[:k] @ hv[:k]
            psiW = float(cpsi[:k] @ hW[:k])
            if mp == 0:
                vp, qp = hv[0] + h_try * f_n, hq[0].copy()
            else:
                vp, qp = cpred[:mp] @ hv[:mp], cpred[:mp] @ hq[:mp]
                vp = np.maximum(vp, 0.5 * hv[0])  # an extrapolated volume stays positive
            try:
                iw = np.empty(self.n)
                iwq = 1.0 / (o.atol + o.rtol)
                kernels.inverse_weights(hv[0], o.rtol, o.atol, iw)
                v, q, ut, _ = self.newton(vp, qp, psi, c, Pext, ns, iw)
            except _NewtonFailure:
                counters[1] += 1
                if not adaptive:
                    return stepper.NEWTON_FAILED_FIXED, t, h_try, nh, last_h
                stepper.drop_order(ostate)
                h = 0.25 * h_try
                if h < h_min * max(1.0, t):
                    return stepper.STEP_TOO_SMALL_NEWTON, t, h, nh, last_h
                continue
            err = 0.0
            if adaptive:
                if mp == 0:
                    err = kernels.rms_weighted(
                        0.5 * (v - vp), np.zeros(self.n), iw, 1.0 / (o.atol + o.rtol)
                    ) * math.sqrt(2.0)
                else:
                    err = kernels.rms_weighted(
                        e * (v - vp), e * (q - qp), iw, 1.0 / (o.atol + o.rtol)
                    )
                if err > 1.0:
                    counters[1] += 1
                    h = stepper.retry_step(
                        hv, hq, ht, nh, t_new, k, err, h_try, v, q, iw, iwq, ostate
                    )
                    if h < h_min * max(1.0, t):
                        return stepper.STEP_TOO_SMALL_ERROR, t, h, nh, last_h
                    continue
            if adaptive:
                if mp == k + 1:
                    h = stepper.next_step(
                        hv, hq, ht, nh, t_new, k, err, h_try, v, q, iw, iwq, o.max_order, ostate
                    )
                else:
                    ostate[1] += 1
                    fac = stepper.step_factor(err, k)
                    h = h_try * min(stepper.growth(k), max(0.2, fac))
            else:
                h = o.fixed_step
            counters[0] += 1
            counters[3] = k
            t = t_new
            last_h = h_try
            hv[1:], hq[1:], hW[1:], ht[1:] = hv[:-1].copy(), hq[:-1].copy(), hW[:-1], ht[:-1]
            hv[0], hq[0], hW[0], ht[0] = v, q, psiW + c * ut, t_new
            nh = min(nh + 1, rows)
        return stepper.REACHED, t, h, nh, last_h


def _log_J_coefficients(schedule, lo, hi):
    """``(a, b)`` with ``ln J_ext(s) = a + b s`` on each interval ``(lo_k, hi_k]`` (no jump
    or kink inside: constant, or the log-linear ramp of :mod:`granflow.protocol`)."""
    segs = schedule.segments
    starts = np.array([g.strain for g in segs])
    logJ = np.log([g.J for g in segs])
    mid = 0.5 * (lo + hi)
    i = np.searchsorted(starts, mid, side="right") - 1
    a = logJ[i].copy()
    b = np.zeros_like(a)
    for k, seg in enumerate(i):
        if seg + 1 < len(segs) and segs[seg + 1].kind == "ramp":
            b[k] = (logJ[seg + 1] - logJ[seg]) / (starts[seg + 1] - starts[seg])
            a[k] = logJ[seg] - b[k] * starts[seg]
    return a, b


def _failure_message(status, t, h, o):
    where = f"at strain {t:.6g}"
    if status == stepper.NEWTON_FAILED_FIXED:
        return (
            f"continuum solver: Newton failed with engine.fixed_step = {o.fixed_step:g} {where}; "
            "use a smaller step"
        )
    if status == stepper.STEP_TOO_SMALL_ERROR:
        return (
            f"continuum solver: the strain step fell below {h:.3g} {where} (the local error "
            "stays above the tolerance); loosen engine.rtol"
        )
    return (
        f"continuum solver: the strain step fell below {h:.3g} {where} (Newton does not "
        "converge); try more engine.cells or a smaller engine.first_step"
    )


def initial_state(scene, cells: int | None = None):
    """The state just after the step (strain 0+): ``(y_over_a, phi, P)`` at the cell centres.

    ``phi`` is the uniform ``phi_i``; ``P`` (units ``eta_f gammadot``) solves the closure's
    constraint at ``J_ext(0)``: for Darcy–Reynolds the elliptic problem
    ``d_y(R^-1 d_y P) + (phi_i - phi_SS(1/P))/gamma0 = 0`` with ``d_y P(0) = 0`` and
    ``P + kappa/(phi R) d_y P = 1/J_ext`` at ``y = H_i``.
    """
    eng = ContinuumEngine(scene, cells=cells)
    v, q = eng.initial()
    return eng.grid.y_centres(v), 1.0 / v, np.exp(q)


class ContinuumSolver(Solver):
    """The 1-D two-phase continuum engine (see the module docstring)."""

    name = "continuum"
    Options = ContinuumOptions
    sections = ("layer",)

    @classmethod
    def check_scene(cls, scene):
        if scene.layer is None:
            raise SceneError(
                "layer.height_over_a",
                "the initial layer height H_i/a (> 0) for the continuum solver",
                None,
            )

    def run(self, scene, hooks: Sequence[Hook] | Hook = (), quick: bool = False):
        """Run ``scene`` to ``protocol.strain`` (see :meth:`ContinuumEngine.run`).

        ``quick=True`` (tests, demos) caps the grid at 50 cells. The continuum engine does not
        checkpoint (a run of the default scene takes milliseconds), so it takes no ``resume``.
        """
        hk = hooks if isinstance(hooks, Hook) else Hooks(hooks)
        cells = min(scene.engine.options.cells, 50) if quick else None
        ContinuumEngine(scene, cells=cells).run(hk)


__all__ = ["SERIES", "ContinuumEngine", "ContinuumSolver", "initial_state"]
