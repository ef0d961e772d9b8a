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

Records: by default the steps land on every record strain (series and profiles), so the
records bound the steps. With ``engine.dense_output`` the steps land exactly on the strains where
the model is not smooth, every jump of ``J_ext`` (the method restarts there), every kink of a
ramp and the final strain; every other series and profile record is filled from the
interpolating polynomial of the accepted step that crosses it (the BDF polynomial of that
step's order through its newest points, as scipy's BDF dense output), so the records do not
bound the steps and do not change them (:func:`granflow.continuum.stepper.dense_record`). At a
record ``v`` (and the wall position, so that ``H`` stays the integrated wall velocity) is
interpolated and ``q`` solved from the constraint ``G(v, q) = 0`` at that ``v``, so that the
pressure and everything derived from it (profiles, series) belong to the interpolated state as
at a step. The records then carry the integrator's own error (the error control sees the steps,
not the records). Fixed steps always land on every record.
Steps that keep being cut near the smallest step (say a cell held at ``phi_c``) fail the run
after :data:`granflow.continuum.stepper.STALL_CUTS` cuts instead of creeping on.

Newton: exact Jacobian from the kernels' analytic flux derivatives and the closure's
``partials``, 2x2 block tridiagonal (interleaved ``(v_i, q_i)``; a banded matrix with bandwidth
3), solved by a numba block-Thomas algorithm (falling back to LAPACK's pivoting
``solve_banded`` if a pivot block is singular). The update is damped so that ``|dq| <= 2`` and
``v`` stays positive; Newton stops when its update is below ``newton_tol`` in the error
norm, or after one iteration when the quadratic convergence measured at a recent step predicts
that (:func:`granflow.continuum.stepper.newton_accepts`); a step whose Newton iteration does
not converge in ``max_newton`` iterations, diverges or leaves the admissible states is cut
by 4. Admissible: every cell below jamming, ``phi < phi_c`` (of the scene's rheology), with a
finite positive ``1/phi`` and ``P`` (:func:`granflow.continuum.stepper.admissible`); this holds
for every Newton iterate and every accepted state, so no run reports a state at or above
``phi_c`` (the state is never clipped: a step that cannot stay admissible down to the smallest
step fails with a :class:`SolverError` naming the protocol keys). After convergence ``v`` is set
to ``psi + c f(v, q)`` exactly, so that ``H = sum v dz`` follows the same BDF formula as
the integrated top-wall velocity to round-off. The smallest step is ``1e-14 max(t, 1e-16)``:
relative to the strain, so the fast transients of the steady-state closure near jamming (a
strain of 1e-17 at ``J_ext = 1e-12``) are resolved right after the step.

Representability (:meth:`ContinuumEngine.check_representable`): before the run, a scene whose
flow double precision cannot represent on its grid is refused with a one-line
:class:`SolverError` naming the keys: ``phi_c - phi_SS(J_ext)`` below a million round-offs, or,
for a rate closure, pressure differences between cells that drive the flow below the round-off
of ``P`` (near jamming ``P = 1/J_ext`` is large and the pressure differences are tiny: at
``J_ext = 1e-12`` on 200 cells they are a relative 1e-17, and the profiles would come out as
round-off noise, past ``phi_c``).

The step loop is one numba function for every scene (:mod:`granflow.continuum.stepper`):
the laws enter through their compiled kernels (:mod:`granflow.laws.kernels`), a law without
one through a call back into its Python methods (:meth:`ContinuumEngine.compiled_laws` says
which). Calls of the step loop are bounded by a budget of step attempts sized from
the measured time per attempt (:data:`CALL_SECONDS`): the records reached go to the hooks after
every call, then ``hooks.tick()`` if the hooks have one (the run store can flush on it), and
Ctrl-C acts between calls. A call that spends its budget returns the whole state, and the next
call continues exactly where it stopped: the trajectory is bit-for-bit the same whatever the
budget (tests/continuum/test_step_calls.py).

Consistent initialisation (strain 0+ and after every jump): ``v`` is continuous, ``q`` solves
``G(v, q) = 0`` by Newton with a backtracking line search on ``|G|`` from the linearised (cosh)
profile, or for a jammed start from a parabolic profile; if that fails, by continuation in the
particle content (``Z s``, ``s`` from 1e-4 up to 1, where a uniform ``P = P_ext`` is exact at
``s -> 0``), then by continuation in ``ln P_ext`` from the state before the jump.

The laws are called through checks: a law (a plugin closure, rheology or drag) that raises,
returns the wrong shape, or NaN at ordinary inputs gives a one-line :class:`SolverError` naming
it (its registered name and class) and what was wrong.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from granflow.continuum import kernels, stepper
from granflow.continuum.grid import LagrangianGrid
from granflow.continuum.options import ContinuumOptions
from granflow.errors import GranflowError, SceneError, SolverError
from granflow.hooks import SERIES, Hook, Hooks, ProfileRecord, RunInfo
from granflow.laws import kernels as law_kernels
from granflow.solvers import Solver

#: engine-specific series written beside :data:`granflow.hooks.SERIES`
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

#: the Newton convergence memory (:func:`granflow.continuum.stepper.newton_accepts`) restarts
#: every CHUNK landing strains and at every jump (as when these were the calls of the numba
#: loop: the trajectories are unchanged, and independent of where the calls stop)
CHUNK = 64
#: with dense output the memory restarts at every landing strain and every DENSE_CHUNK records
#: (a call holds at most that many records; the last record of a call is landed on)
DENSE_CHUNK = 4096

#: wall time aimed at per call of the step loop: the records reached are handed to the hooks
#: after every call and Ctrl-C acts between calls. Numba code cannot read the clock, so a call
#: is bounded by a number of step attempts sized from the measured time per attempt.
CALL_SECONDS = 0.15
#: step attempts of the first call, and the largest growth of the budget from one call to the
#: next (a first call that includes compiling measures a slow step: the budget catches up)
FIRST_BUDGET = 32
BUDGET_GROWTH = 4

#: ``engine.fixed_step`` is refused when the run would need more steps than this
MAX_FIXED_STEPS = 1e10

#: a rate closure's run is refused when the round-off of the volume rate, integrated over
#: the closure's relaxation strain, exceeds both this many times the tolerance on ``1/phi``
#: and the fraction ROUNDOFF_SIGNAL of the change of ``1/phi`` the flow makes (or of the
#: distance to jamming, if smaller): the measured round-off errors of such runs are 0.07 to
#: 0.6 times that estimate
ROUNDOFF_LIMIT = 2.0
ROUNDOFF_SIGNAL = 0.01
#: ``phi_c - phi_SS(J)`` must exceed this many round-offs of ``phi_c``
JAMMING_ROUNDOFFS = 1e6

#: one touching layer of mean-size wall disks per unit length (``kappa = "auto"`` -> 3 pi)
WALL_PARTICLES_PER_LENGTH = 0.5


def law_label(section: str, law) -> str:
    """How error messages name a scene's law: ``closure law 'name' (module.Class)``, and its
    entry point and distribution when it was registered as a plugin."""
    cls = type(law)
    name = getattr(law, "name", "") or "?"
    label = f"{section} law '{name}' ({cls.__module__}.{cls.__qualname__}"
    try:
        from granflow.registry import describe_class

        where = describe_class(cls)
    except Exception:  # the label must never fail
        where = ""
    if where and not where.endswith(f"{cls.__module__}.{cls.__qualname__}"):
        label += f"; registered as {where}"
    return label + ")"


def _one_line(text, limit=200) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _ordinary(*arrays) -> np.ndarray:
    """Cells where every one of ``arrays`` is an ordinary finite number (below 1e300 in
    magnitude): a law must return finite values there."""
    ok = True
    for a in arrays:
        a = np.abs(np.asarray(a, dtype=float))
        ok = ok & np.isfinite(a) & (a < 1e300)
    return np.asarray(ok)


class _PythonLaws:
    """The Python fallback of the step loop: the laws without a compiled kernel, called back
    from numba through a ctypes function pointer (:attr:`granflow.continuum.stepper.Model.python`).

    Called with a ``PY_*`` code, it evaluates that law's vectorised Python methods at the
    loop's iterate (``work.v``, ``work.q``, ``work.f``; ``work.cells.P = e^q``) through the
    engine's checked calls and writes the results into the work arrays. An exception (a
    :class:`SolverError` naming a faulty law, a KeyboardInterrupt) cannot cross the C frame:
    it is kept on the engine, :data:`~granflow.continuum.stepper.LAW_RAISED` returned, and the
    engine re-raises it when the loop returns.
    """

    def __init__(self, engine, work):
        import ctypes

        self._engine = engine
        self._work = work
        self._cfunc = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_int64)(self._call)
        self._address = ctypes.cast(self._cfunc, ctypes.c_void_p).value

    @staticmethod
    def numba_type():
        from numba import types

        return types.FunctionType(types.int32(types.int64))

    def __wrapper_address__(self):  # numba's protocol for first-class function objects
        return self._address

    def _call(self, code):
        eng, w = self._engine, self._work
        c = w.cells
        try:
            if code == stepper.PY_CLOSURE:
                F, Fphi, Fdot, FP = eng.closure_terms(w.v, w.q, w.f)
                c.F[:], c.F_phi[:], c.F_phidot[:], c.F_P[:] = F, Fphi, Fdot, FP
            elif code == stepper.PY_RHEOLOGY:
                P = c.P
                c.phi_ss[:] = eng._values("rheology", "phi_ss_of_P", (P,), eng.n, P=P)
                c.dphi_ss_dlogP[:] = eng._values("rheology", "dphi_ss_dlogP", (P,), eng.n, P=P)
            elif code == stepper.PY_DRAG:
                w.m[:], w.dm[:] = eng.mobility(w.v)
            return stepper.LAW_OK
        except BaseException as exc:  # re-raised by the engine
            eng._law_error = exc
            return stepper.LAW_RAISED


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
        # the top wall's contract with the continuum engine (a SceneError naming the law if
        # the wall does not give it)
        self.kappa = float(scene.walls.top.hydraulic_resistance(WALL_PARTICLES_PER_LENGTH))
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
        self._const_drag = bool(self._call("drag", "is_constant"))
        rc = getattr(self.rheology, "phi_c", math.inf)
        self.phi_c = float(rc) if isinstance(rc, (int, float)) and rc > 0 else math.inf
        if self._const_drag:
            phi = np.array([self.phi_i])
            R = float(self._values("drag", "resistance", (phi,), 1, phi=phi)[0])
            if not (math.isfinite(R) and R > 0):
                raise SolverError(
                    f"continuum solver: the {law_label('drag', self.drag)} gives the "
                    f"resistance R = {R!r} at phi = {self.phi_i:.6g}; expected a finite R > 0"
                )
            self._m = np.full(n, 1.0 / R)
            self._dm = np.zeros(n)
        self.newton_iterations = 0
        self._law_error: BaseException | None = None
        self.banded_fallbacks = 0
        #: step attempts per call of the step loop; None: sized from the measured step time
        self.step_budget: int | None = None
        #: dense-output records solve the pressure from the constraint at the interpolated
        #: state (False: the interpolated pressure, as DAE codes' dense output; benchmarks)
        self.record_constraint = True
        #: accepted, rejected, Newton iterations, order: live during :meth:`run`
        self.counters = np.zeros(4, dtype=np.int64)

    # ------------------------------------------------------------------ calling the laws
    def _law(self, section):
        return {"closure": self.closure, "rheology": self.rheology, "drag": self.drag}[section]

    def _culprit(self, exc, section):
        """The scene law (section, law, method) whose own code raised ``exc``: the innermost
        frame of the traceback that is a method of one of the laws (else ``section``'s)."""
        laws = {id(self._law(k)): k for k in ("closure", "rheology", "drag")}
        found = None
        tb = exc.__traceback__
        while tb is not None:
            owner = tb.tb_frame.f_locals.get("self")
            if id(owner) in laws and owner is self._law(laws[id(owner)]):
                found = (laws[id(owner)], owner, tb.tb_frame.f_code.co_name)
            tb = tb.tb_next
        return found

    def _call(self, section, method, *args):
        """``law.method(*args)`` for the scene law of ``section``; an exception inside a law
        becomes a one-line :class:`SolverError` naming the law (registered name and class).
        """
        law = self._law(section)
        try:
            attr = getattr(law, method)
            return attr(*args) if callable(attr) else attr
        except (GranflowError, KeyboardInterrupt):
            raise
        except Exception as exc:
            sec, culprit, where = self._culprit(exc, section) or (section, law, method)
            raise SolverError(
                f"continuum solver: the {law_label(sec, culprit)} raised "
                f"{type(exc).__name__} in {where}: {_one_line(exc)}"
            ) from exc

    def _array(self, section, method, out, n):
        """``out`` as a float array of ``n`` values (a scalar or a 1-element array is
        broadcast); anything else is a :class:`SolverError` naming the law."""
        try:
            a = np.asarray(out, dtype=float)
        except (TypeError, ValueError):
            a = None
        if a is None or a.dtype == object:
            raise SolverError(
                f"continuum solver: the {law_label(section, self._law(section))} returned "
                f"{_one_line(repr(out), 60)} from {method}; expected an array of {n} numbers"
            )
        if a.shape != (n,):
            if a.size != 1 or a.ndim > 1:
                raise SolverError(
                    f"continuum solver: the {law_label(section, self._law(section))} returned "
                    f"an array of shape {a.shape} from {method} for {n} cells; expected "
                    f"shape ({n},)"
                )
            a = np.broadcast_to(a.reshape(()), (n,))
        return np.ascontiguousarray(a)

    def _values(self, section, method, args, n, **inputs):
        """:meth:`_call` then :meth:`_array`; a NaN where every input in ``inputs`` is an
        ordinary number is a :class:`SolverError` naming the law, the method and the cell."""
        a = self._array(section, method, self._call(section, method, *args), n)
        self._check_nan(section, method, a, inputs)
        return a

    def _check_nan(self, section, method, a, inputs):
        bad = np.isnan(a)
        if not bad.any():
            return
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for key, x in inputs.items():
                x = np.broadcast_to(np.asarray(x, dtype=float), a.shape)
                # phi, P and J must also be positive with a finite inverse
                bad = bad & (_ordinary(x, 1.0 / x) & (x > 0) if key in "phi P J" else _ordinary(x))
        if not bad.any():
            return
        i = int(np.flatnonzero(bad)[0])
        where = ", ".join(
            f"{k} = {float(np.broadcast_to(x, a.shape)[i]):.6g}" for k, x in inputs.items()
        )
        sec, law = section, self._law(section)
        if section == "closure" and "P" in inputs:
            # the closure calls the rheology: blame the rheology if it gives the NaN
            P = np.atleast_1d(np.broadcast_to(inputs["P"], a.shape)[i : i + 1])
            for m in ("phi_ss_of_P", "dphi_ss_dlogP"):
                val = np.asarray(self._call("rheology", m, P), dtype=float)
                if not np.all(np.isfinite(val)):
                    sec, law, method = "rheology", self.rheology, m
                    break
        raise SolverError(
            f"continuum solver: the {law_label(sec, law)} returned NaN from {method} at "
            f"{where} (cell {i} of {a.size}); a law must give finite values there"
        )

    def _friction(self, P):
        """``mu(1/P)`` of the rheology, of the shape of ``P``: a law that raises, returns
        another shape or a non-finite friction is a :class:`SolverError` naming it."""
        with np.errstate(divide="ignore"):
            J = 1.0 / P
            out = self._call("rheology", "mu", J)
        try:
            mu = np.broadcast_to(np.asarray(out, dtype=float), np.shape(P))
        except (TypeError, ValueError):
            raise SolverError(
                f"continuum solver: the {law_label('rheology', self.rheology)} returned "
                f"{_one_line(repr(out), 60)} from mu for J of shape {np.shape(P)}; expected "
                "an array of that shape"
            ) from None
        bad = ~np.isfinite(mu)
        if bad.any():
            k = np.unravel_index(int(np.flatnonzero(bad)[0]), bad.shape)
            raise SolverError(
                f"continuum solver: the {law_label('rheology', self.rheology)} returned "
                f"mu = {float(mu[k])!r} at J = {float(np.asarray(J)[k]):.6g}; a law must give "
                "finite values there"
            )
        return mu

    # ------------------------------------------------------------------ local laws
    def mobility(self, v):
        """``m = 1/R(phi)`` and ``dm/dv`` per cell."""
        if self._const_drag:
            return self._m, self._dm
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            phi = 1.0 / v
        R = self._values("drag", "resistance", (phi,), self.n, phi=phi)
        dR = self._values("drag", "dresistance_dphi", (phi,), self.n, phi=phi)
        ok = _ordinary(phi) & (phi < self.phi_c)
        wrong = ok & ~(np.isfinite(R) & (R > 0) & np.isfinite(dR))
        if wrong.any():
            i = int(np.flatnonzero(wrong)[0])
            raise SolverError(
                f"continuum solver: the {law_label('drag', self.drag)} gives "
                f"R = {float(R[i]):.6g}, dR/dphi = {float(dR[i]):.6g} at phi = {phi[i]:.6g} "
                f"(cell {i} of {self.n}); expected "
                "a finite resistance R > 0 and a finite derivative"
            )
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return 1.0 / R, dR * phi * phi / (R * R)

    def closure_terms(self, v, q, f):
        """``F`` and its partials at ``phi = 1/v``, ``phidot = -phi^2 f``, ``P = e^q``.

        Floating-point errors of a wild Newton iterate give non-finite values here (not an
        exception); the callers treat them as a failed iteration. A law that raises, returns
        the wrong shape or NaN at ordinary inputs is a :class:`SolverError` naming it.
        """
        n = v.size
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            phi = 1.0 / v
            pd = -phi * phi * f
            P = np.exp(q)
            inputs = {"phi": phi, "phidot": pd, "P": P}
            args = (phi, pd, P, self.rheology)
            F = self._values("closure", "residual", args, n, **inputs)
            Fphi, Fdot, FP = self._partials(args, n, inputs)
        return F, Fphi, Fdot, FP

    def _partials(self, args, n, inputs):
        """The closure's ``partials`` checked like :meth:`_values` (three arrays)."""
        parts = self._call("closure", "partials", *args)
        if not (isinstance(parts, (tuple, list)) and len(parts) == 3):
            raise SolverError(
                f"continuum solver: the {law_label('closure', self.closure)} returned "
                f"{_one_line(repr(parts), 60)} from partials; expected the three arrays "
                "(dF/dphi, dF/dphidot, dF/dP)"
            )
        out = [self._array("closure", "partials", a, n) for a in parts]
        for a in out:
            self._check_nan("closure", "partials", a, inputs)
        return out

    def flux(self, v, q, Pext, dz=None):
        m, dm = self.mobility(v)
        return kernels.flux_divergence(
            v, q, m, dm, self.dz if dz is None else dz, Pext, self.kappa, self.f, *self.bands
        )

    # ------------------------------------------------------------------ the compiled loop
    def compiled_laws(self) -> dict[str, bool]:
        """Which of the scene's laws the step loop runs on their compiled kernels
        (:mod:`granflow.laws.kernels`); the others run on the Python fallback. A constant drag
        needs no kernel (its mobility is computed once); ``engine.jit = false`` puts every
        law on the fallback."""
        jit = self.options.jit
        rheo = jit and law_kernels.kernel_of(self.rheology, "rheology") is not None
        closure = jit and rheo and law_kernels.kernel_of(self.closure, "closure") is not None
        drag = self._const_drag or (jit and law_kernels.kernel_of(self.drag, "drag") is not None)
        return {"rheology": bool(rheo), "closure": bool(closure), "drag": bool(drag)}

    def step_loop(self, work: stepper.Work):
        """The :class:`~granflow.continuum.stepper.Model` of this run and the compiled
        :func:`~granflow.continuum.stepper.advance_targets`.

        The loop is compiled (or loaded from numba's cache) once for all laws: every kernel
        reaches it as a first-class function pointer of the one type ``void(float64[::1],
        Cells)``, its parameters as a ``float64[::1]`` array (:mod:`granflow.laws.parameters`).
        A law costs only its own kernel's compilation, cached in its own module's file, and
        the loop's cache never holds a plugin's code.
        """
        from granflow.laws.compiled import no_kernel
        from granflow.laws.parameters import pack

        compiled = self.compiled_laws()
        python_laws = 0
        if not compiled["closure"]:
            python_laws |= stepper.PY_CLOSURE
        elif not compiled["rheology"]:
            python_laws |= stepper.PY_RHEOLOGY
        if not self._const_drag and not compiled["drag"]:
            python_laws |= stepper.PY_DRAG
        slots = {}
        for kind, law, bit in (
            ("rheology", self.rheology, stepper.PY_RHEOLOGY | stepper.PY_CLOSURE),
            ("closure", self.closure, stepper.PY_CLOSURE),
            ("drag", self.drag, stepper.PY_DRAG),
        ):
            kernel = law_kernels.kernel_of(law, kind)
            if kernel is None or python_laws & bit or (kind == "drag" and self._const_drag):
                kernel, packed = no_kernel, pack(())
            else:
                packed = law_kernels.packed_parameters(law, self._call(kind, "kernel_parameters"))
            slots[kind] = (_kernel_pointer(kernel, packed.cls), packed.array)
        callback = _PythonLaws(self, work)
        self._python_laws = callback  # kept alive while the loop may call it
        if self._const_drag:
            work.m[:] = self._m
            work.dm[:] = self._dm
        model = stepper.Model(
            float(self.dz),
            float(self.kappa),
            float(self.phi_c),
            bool(self._const_drag),
            int(python_laws),
            *slots["rheology"],
            *slots["closure"],
            *slots["drag"],
            callback,
        )
        return model, compiled_loop()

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
                one, zero, P = np.array([phi_t]), np.zeros(1), np.array([Pb])
                args, ins = (one, zero, P, self.rheology), {"phi": one, "phidot": zero, "P": P}
                F = self._values("closure", "residual", args, 1, **ins)
                _, Fd, _ = self._partials(args, 1, ins)
                with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                    rate = -float(F[0]) / float(Fd[0])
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
        one, zero, P = np.array([phi_t]), np.zeros(1), np.array([P_t])
        _, Fd, FP = self._partials(
            (one, zero, P, self.rheology), 1, {"phi": one, "phidot": zero, "P": P}
        )
        Fd, FP = float(Fd[0]), float(FP[0])
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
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

        Newton from the linearised profile (:meth:`_guess_q`); if that fails, continuation in
        the particle content (``Z s``, ``s`` from 1e-4 up to 1: at ``s -> 0`` the uniform
        ``P = Pext`` is exact), then continuation in ``ln P_ext`` from ``P_prev_ext``, where
        ``q_prev`` is consistent.

        Raises
        ------
        SolverError
            If none converges (naming the closure and the protocol keys).
        """
        guess = self._guess_q(v, q_prev, P_prev_ext, Pext, jammed)
        q = self._constraint_newton(v, guess, Pext, self.dz)
        if q is not None:
            return q
        q, why = self._depth_continuation(v, Pext)
        if q is not None:
            return q
        if q_prev is not None and P_prev_ext is not None and P_prev_ext != Pext:
            q = self._pressure_continuation(v, q_prev, P_prev_ext, Pext)
            if q is not None:
                return q
            why += "; continuation in J_ext from the state before the step failed too"
        roundoff = self._roundoff()
        if roundoff:
            raise SolverError(
                f"continuum solver: no consistent initial pressure at J_ext = {1 / Pext:.3g}: "
                f"{roundoff}"
            )
        raise SolverError(
            f"continuum solver: no consistent initial pressure at J_ext = {1 / Pext:.3g} for "
            f"the {law_label('closure', self.closure)} ({why}; {self._protocol_keys()}); "
            "try more engine.cells or a smaller step in J_ext"
        )

    def _depth_continuation(self, v, Pext):
        """Continuation in the particle content; ``(q, None)`` or ``(None, why)``."""
        s, ds_log = 1e-4, math.log(10.0)
        q = self._constraint_newton(v, np.full(self.n, math.log(Pext)), Pext, self.dz * s)
        if q is None:
            return None, "Newton failed even for a thin layer"
        while s < 1.0:
            s_try = min(1.0, s * math.exp(ds_log))
            q_try = self._constraint_newton(v, q, Pext, self.dz * s_try)
            if q_try is None:
                ds_log *= 0.5
                if ds_log < 1e-4:
                    return None, f"continuation in the layer depth stalled at {s:.3g} of it"
                continue
            s, q = s_try, q_try
            ds_log = min(ds_log * 2.0, math.log(10.0))
        return q, None

    def _pressure_continuation(self, v, q, P0, P1):
        """Continuation in ``ln P_ext`` from ``P0`` (``q`` consistent there) to ``P1``."""
        a, b = math.log(P0), math.log(P1)
        x, dx = 0.0, 0.125
        while x < 1.0:
            x_try = min(1.0, x + dx)
            Pa, Pb = math.exp(a + (b - a) * x), math.exp(a + (b - a) * x_try)
            q_try = self._constraint_newton(v, self._guess_q(v, q, Pa, Pb, False), Pb, self.dz)
            if q_try is None:
                dx *= 0.5
                if dx < 1e-6:
                    return None
                continue
            x, q = x_try, q_try
            dx = min(2.0 * dx, 0.5)
        return q

    def _protocol_keys(self) -> str:
        """The protocol keys of the step as the scene gave them, for messages."""
        given = dict(getattr(self.scene.protocol, "given", ()) or ())
        if not given:
            given = {"J_initial": self.schedule.J_initial, "J_final": self.schedule.J_final}
        Js = [g.J for g in self.schedule.segments]
        return ", ".join(
            f"protocol.{k} = {v:g}"
            if isinstance(v, (int, float))
            else f"protocol.{k} (J_ext from {min(Js):g} to {max(Js):g})"
            for k, v in given.items()
        )

    # ------------------------------------------------------------------ observables
    def observables(self, strain, v, q, J_ext):
        """The :data:`~granflow.hooks.SERIES` record of a state."""
        P = np.exp(q)
        H = self.grid.height(v)
        mu = self._friction(P)
        return {
            "strain": float(strain),
            "J_ext": float(J_ext),
            "H_over_a": H,
            "phi_mean": self.grid.Z / H,
            "Pp_bottom_over_Pext": self.grid.bottom_value(P) * J_ext,
            "Pp_mean_over_Pext": self.grid.depth_average(P, v) * J_ext,
            "tau_mean_over_Pext": self.grid.depth_average(mu * P, v) * J_ext,
        }

    def check_representable(self):
        """Refuse (:class:`SolverError` naming the keys) a scene whose flow double precision
        cannot represent on this grid.

        - ``phi_c - phi_SS(J)`` at the smallest ``J_ext`` must be many round-offs of ``phi_c``.
        - Rate closures: the pressure differences between cells that drive the flow must be
          resolved by ``P`` in double precision. One round-off of ``P`` (relative
          ``max(ulp(ln P), eps)``) in a cell changes its volume rate by
          ``df = 2 m P max(ulp(ln P), eps) / dz^2`` (mobility ``m = 1/R``); over the closure's
          relaxation strain ``gamma0`` that is an error ``gamma0 df`` in ``1/phi``, which must
          stay within :data:`ROUNDOFF_LIMIT` times the tolerance ``atol + rtol/phi`` or within
          :data:`ROUNDOFF_SIGNAL` of the change of ``1/phi`` the flow makes (and of the
          distance to jamming). Beyond both the solution is round-off noise (at
          ``J_ext = 1e-12`` on 200 cells the profiles scattered 30 times the step's own
          change, and phi went past phi_c).
        """
        J_i = self.schedule.J_initial
        Js = [J for J in (J_i, *(g.J for g in self.schedule.segments)) if J > 0]
        if J_i > 0 and max(Js) == min(Js):
            return  # no change of J_ext: the steady state is exact to round-off
        J_min = min(Js)
        if math.isfinite(self.phi_c):
            J = np.array([J_min])
            phi = self._values("rheology", "phi_ss", (J,), 1, J=J)[0]
            gap, ulp = self.phi_c - float(phi), float(np.spacing(self.phi_c))
            if not gap > JAMMING_ROUNDOFFS * ulp:
                raise SolverError(
                    f"continuum solver: J_ext = {J_min:g} is too close to jamming for double "
                    f"precision ({self._protocol_keys()}): phi_c - phi_SS = {gap:.3g} is "
                    f"{gap / ulp:.3g} round-offs of phi_c = {self.phi_c:g}, at least "
                    f"{JAMMING_ROUNDOFFS:.0e} needed; use a larger J_ext"
                )
        why = self._roundoff()
        if why:
            raise SolverError(f"continuum solver: round-off would dominate this flow: {why}")

    def _roundoff(self) -> str:
        """Why a rate closure's flow is below the round-off of ``P`` on this grid (see
        :meth:`check_representable`), with the keys and what would do; "" if it is not."""
        J_i = self.schedule.J_initial
        Js = [J for J in (J_i, *(g.J for g in self.schedule.segments)) if J > 0]
        if not self.closure.uses_rate or (J_i > 0 and max(Js) == min(Js)):
            return ""
        J_min = min(Js)
        g0 = float(self._call("closure", "relaxation_strain"))
        if not (math.isfinite(g0) and g0 > 0):
            return ""
        o = self.options
        J = np.asarray(Js, dtype=float)
        phis = np.array([self.phi_i, *self._values("rheology", "phi_ss", (J,), J.size, J=J)])
        if self._const_drag:
            m = float(self._m[0])
        else:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                R = self._values("drag", "resistance", (phis,), phis.size, phi=phis)
            m = float(np.max(1.0 / R))
        tol = o.atol + o.rtol / float(np.min(phis))
        # the change of 1/phi the flow makes, and the densest state's distance to jamming
        v = 1.0 / phis
        scale = float(np.max(v) - np.min(v))
        if math.isfinite(self.phi_c):
            scale = min(scale, float(np.min(v)) - 1.0 / self.phi_c)

        def error(J, cells):
            P = 1.0 / J
            rel = max(float(np.spacing(abs(math.log(P)))), float(np.finfo(float).eps))
            return g0 * 2.0 * m * P * rel / (self.grid.Z / cells) ** 2

        err = error(J_min, self.n)
        limit = max(ROUNDOFF_LIMIT * tol, ROUNDOFF_SIGNAL * scale)
        if err <= limit:
            return ""
        hints = []
        lo, hi = math.log(J_min), math.log(max(1.0, *Js))
        if error(math.exp(hi), self.n) <= limit:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if error(math.exp(mid), self.n) > limit else (lo, mid)
            hints.append(f"J_ext >= {math.exp(hi):.2g}")
        cells = int(self.n * math.sqrt(limit / err))
        if cells >= 4:
            hints.append(f"at most {cells} engine.cells")
        R = getattr(self.drag, "resistance_", None)
        if isinstance(R, (int, float)):
            drag = f"drag.resistance = {R:g}"
            hints.append(f"drag.resistance >= {R * err / limit:.2g}")
        else:
            drag = f"R = {1 / m:.3g}"
        return (
            "the pressure differences between cells that drive it are below the resolution "
            f"of P = {1 / J_min:.3g} in double precision (the rate round-off over the "
            f"relaxation strain, {err:.2g} in 1/phi, exceeds {ROUNDOFF_LIMIT:g} times the "
            f"tolerance {tol:.2g} and {ROUNDOFF_SIGNAL:.0%} of the change of 1/phi "
            f"({max(scale, 0.0):.2g}); it grows as 1/J_ext, 1/R and cells^2: "
            f"{self._protocol_keys()}, {drag}, engine.cells = {self.n})"
            + (f"; use {' or '.join(hints)}" if hints else "")
        )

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
        ostate = stepper.order_state()  # the order selection's record

        def restart(v, q, W, J):
            hv[0], hq[0], hW[0] = v, q, W
            ostate["order"], ostate["steps"], ostate["stalls"] = 1, 0, 0
            ht[:] = 0.0
            ht[0] = t
            h0 = o.fixed_step if o.fixed_step is not None else o.first_step
            return self._rate(v, q, 1.0 / J), h0

        self.check_representable()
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
        work = stepper.Work.empty(n, self.phi_c)
        model, advance_targets = self.step_loop(work)
        hist = stepper.History(hv, hq, hW, ht)
        targets = np.asarray(targets, dtype=float)
        lo = np.concatenate([[0.0], targets[:-1]])
        la, lb = _log_J_coefficients(sched, lo, targets)
        is_jump = np.array([s in jumps for s in targets], dtype=bool)
        # landed on exactly: every record (step-on-records), or with dense output the jumps,
        # the kinks of J_ext and the final strain (the others are filled from the BDF
        # polynomial of the step that crosses them)
        dense = bool(o.dense_output) and o.fixed_step is None
        land = np.ones(targets.size, dtype=bool)
        if dense:
            landings = jumps | {final} | {float(s) for s in sched.kinks()}
            land = np.array([s in landings for s in targets.tolist()], dtype=bool)
        opts = stepper.StepOptions(
            float(o.rtol),
            float(o.atol),
            float(o.newton_tol),
            int(o.max_newton),
            float(o.fixed_step or 0.0),
            float(o.max_step or 0.0),
            int(o.max_order),
            bool(self.record_constraint),
        )
        # Calls of the step loop are bounded by a budget of step attempts (about CALL_SECONDS
        # of work): after each call the records reached go to the hooks, then ``hooks.tick()``
        # if they have one, and Ctrl-C takes effect. A call that spends its budget returns
        # PAUSED with the whole state in (t, h, nh, the history, ostate, ns) and the next one
        # resumes exactly there: the trajectory does not depend on the budget.
        self.counters = counters
        ns = stepper.newton_memory()
        budget = np.zeros(1, dtype=np.int64)
        size = int(self.step_budget) if self.step_budget else FIRST_BUDGET
        tick = getattr(hooks, "tick", None)
        k0 = chunk_end = 0
        while k0 < targets.size:
            if k0 >= chunk_end:
                # a chunk ends at a jump (re-initialised in Python) or after CHUNK targets;
                # with dense output at the next landing or after DENSE_CHUNK records (its last
                # record is landed on)
                if dense:
                    chunk_end = min(k0 + DENSE_CHUNK, targets.size)
                    jj = np.flatnonzero(land[k0:chunk_end])
                else:
                    chunk_end = min(k0 + CHUNK, targets.size)
                    jj = np.flatnonzero(is_jump[k0:chunk_end])
                if jj.size:
                    chunk_end = k0 + int(jj[0]) + 1
                ns["K"], ns["since"] = -1.0, 0.0
            k1 = chunk_end
            m_ = k1 - k0
            out = stepper.Landed(
                np.empty((m_, n)),
                np.empty((m_, n)),
                np.empty(m_),
                np.empty(m_),
                np.empty((m_, 4), dtype=np.int64),
            )
            out_v, out_q, out_W, out_h, out_c = out
            budget[0] = size
            tried, t_call = int(counters[0] + counters[1]), time.perf_counter()
            self._law_error = None
            calls = stepper.Records(targets[k0:k1], land[k0:k1], la[k0:k1], lb[k0:k1])
            status, done, t, h, nh = advance_targets(
                float(t), calls, float(h), hist, int(nh), f_n, model, opts, counters, out, work,
                ostate, ns, budget,
            )  # fmt: skip
            if self._law_error is not None:
                err, self._law_error = self._law_error, None
                raise err
            if not self.step_budget:
                size = _next_budget(size, int(counters[0] + counters[1]) - tried, t_call)
            ts = targets[k0 : k0 + done]
            Js = np.exp(la[k0 : k0 + done] + lb[k0 : k0 + done] * ts)
            if status not in (stepper.REACHED, stepper.PAUSED):
                self._emit(
                    hooks, t_wall, ts, out_v, out_q, out_W, Js, out_h, out_c, records, profiles
                )
                raise SolverError(self._failure_message(status, t, h))
            if status == stepper.REACHED:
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
            k0 += done
            if tick is not None:
                tick()
        self.steps, self.rejected = int(counters[0]), int(counters[1])
        self.newton_iterations += int(counters[2])

    def _emit(self, hooks, t_wall, ts, vs, qs, Ws, Js, hs, cs, records, profiles):
        """Series records and profiles for the landed strains ``ts`` (states ``vs, qs``)."""
        tl = np.asarray(ts, dtype=float).tolist()
        keep = [k for k, t in enumerate(tl) if t in records or t == 0.0 or t in profiles]
        if not keep:
            return
        vs = np.asarray(vs)[keep]
        P = np.exp(np.asarray(qs)[keep])
        dz = self.dz
        vsum = vs.sum(axis=1)
        mu = self._friction(P)
        P_mean = np.einsum("ij,ij->i", P, vs) / vsum
        tau_mean = np.einsum("ij,ij->i", mu * P, vs) / vsum
        P0 = (9.0 * P[:, 0] - P[:, 1]) / 8.0
        J = np.asarray(Js, dtype=float)[keep]
        H = vsum * dz
        c = np.asarray(cs, dtype=float)[keep]
        seconds = time.perf_counter() - t_wall
        columns = zip(
            [tl[k] for k in keep],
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
        names = (*SERIES, *EXTRA_SERIES)
        for j, row in enumerate(columns):
            t = row[0]
            if t in records or t == 0.0:
                hooks.record(dict(zip(names, (*row, seconds), strict=True)))
            if t in profiles:
                J = row[1]
                hooks.profile(ProfileRecord(t, self.grid.y_centres(vs[j]), 1.0 / vs[j], P[j] * J))

    def _failure_message(self, status, t, h):
        o = self.options
        where = f"at strain {t:.6g}"
        jam = f"a cell at or above phi_c = {self.phi_c:g}"
        if status == stepper.LAWS_FAILED:
            return (
                f"continuum solver: the {law_label('drag', self.drag)} kernel gives a "
                f"non-finite or non-positive resistance below phi_c {where}; expected a finite "
                "resistance R > 0 and a finite derivative"
            )
        if status == stepper.NEWTON_FAILED_FIXED:
            return (
                f"continuum solver: Newton failed with engine.fixed_step = {o.fixed_step:g} "
                f"{where}; use a smaller engine.fixed_step"
            )
        if status == stepper.JAMMED_FIXED:
            return (
                f"continuum solver: engine.fixed_step = {o.fixed_step:g} puts {jam} {where} "
                f"({self._protocol_keys()}); use a smaller engine.fixed_step or adaptive steps"
            )
        if status == stepper.STEP_TOO_SMALL_JAMMED:
            return (
                f"continuum solver: every strain step down to {h:.3g} {where} puts {jam} "
                f"(the flow is too close to jamming for this grid and tolerance: "
                f"{self._protocol_keys()}); use a larger J_ext or fewer engine.cells"
            )
        if status == stepper.STEP_TOO_SMALL_ERROR:
            return (
                f"continuum solver: the strain step fell below {h:.3g} {where} (the local error "
                f"stays above the tolerance; {self._protocol_keys()}); loosen engine.rtol"
            )
        return (
            f"continuum solver: the strain step fell below {h:.3g} {where} (Newton does not "
            f"converge; {self._protocol_keys()}); try more engine.cells or a smaller "
            "engine.first_step"
        )

    def _rate(self, v, q, Pext):
        self.flux(v, q, Pext)
        return self.f.copy()


def _loop_types():
    """The numba types of the step loop's arguments other than the model (one set for every
    run: they do not depend on the number of cells)."""
    global _LOOP_TYPES
    if _LOOP_TYPES is None:
        from numba import typeof, types

        n, rows = 1, 2
        hist = stepper.History(
            np.zeros((rows, n)), np.zeros((rows, n)), np.zeros(rows), np.zeros(rows)
        )
        landed = stepper.Landed(
            np.zeros((1, n)), np.zeros((1, n)), np.zeros(1), np.zeros(1), np.zeros((1, 4), np.int64)
        )
        opts = stepper.StepOptions(1.0, 1.0, 1.0, 1, 0.0, 0.0, 1, True)
        records = stepper.Records(np.zeros(1), np.zeros(1, dtype=bool), np.zeros(1), np.zeros(1))
        work = stepper.Work.empty(n, 1.0)
        _LOOP_TYPES = {
            "hist": typeof(hist),
            "landed": typeof(landed),
            "opts": typeof(opts),
            "records": typeof(records),
            "work": typeof(work),
            "cells": typeof(work.cells),
            "vec": types.float64[::1],
            "ivec": types.int64[::1],
            "order_state": typeof(stepper.order_state()),
            "newton_memory": typeof(stepper.newton_memory()),
        }
    return _LOOP_TYPES


_LOOP_TYPES = None
#: memo of the kernels' pointers and of the compiled loop (numba's own cache is on disk; this
#: only saves looking them up again in the same process)
_KERNEL_POINTERS: dict = {}
_LOOP = None


class _KernelPointer:
    """A compiled kernel as the step loop receives it: the address of its C wrapper, found
    once (numba's protocol for first-class function objects; handing the loop the dispatcher
    itself would look the compiled version up again at every call of the loop).

    The kernel is compiled for ``(ParametersType(cls), Cells)``, whose machine types are
    those of ``(float64[::1], Cells)``: the pointer has the loop's one kernel type."""

    def __init__(self, kernel, sig):
        self.kernel = kernel  # keeps the compiled code alive
        cres = kernel.get_compile_result(sig)
        self._address = cres.library.get_pointer_to_function(cres.fndesc.llvm_cfunc_wrapper_name)

    def __wrapper_address__(self):
        return self._address


def _kernel_pointer(kernel, params_cls):
    """The pointer to ``kernel`` for its parameters ``params_cls`` (a NamedTuple class),
    compiling it (or loading it from its cache) on first use."""
    key = (kernel, params_cls)
    if key not in _KERNEL_POINTERS:
        sig = law_kernels.compile_kernel(kernel, params_cls)
        _KERNEL_POINTERS[key] = _KernelPointer(kernel, sig)
    return _KERNEL_POINTERS[key]


def kernel_type():
    """The one first-class function type of every law kernel in the step loop,
    ``void(float64[::1], Cells)``."""
    from numba import types

    from granflow.laws.parameters import ERASED

    return types.FunctionType(types.void(ERASED, _loop_types()["cells"]))


def compiled_loop():
    """:func:`granflow.continuum.stepper.advance_targets` compiled for its one signature
    (any laws), or loaded from numba's cache."""
    global _LOOP
    if _LOOP is None:
        from numba import types

        from granflow.laws.parameters import ERASED

        T = _loop_types()
        f8, i8, vec, ivec = types.float64, types.int64, T["vec"], T["ivec"]
        kt = kernel_type()
        model_type = types.NamedTuple(
            [f8, f8, f8, types.boolean, i8, kt, ERASED, kt, ERASED, kt, ERASED,
             _PythonLaws.numba_type()],
            stepper.Model,
        )  # fmt: skip
        sig = (
            f8, T["records"], f8, T["hist"], i8, vec, model_type, T["opts"], ivec, T["landed"],
            T["work"], T["order_state"], T["newton_memory"], ivec,
        )  # fmt: skip
        _LOOP = stepper.advance_targets.compile(sig)
    return _LOOP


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


def _next_budget(size, used, t_call):
    """The step budget of the next call: :data:`CALL_SECONDS` at the time per attempt measured
    over the last call (``used`` attempts since ``t_call``), growing at most
    :data:`BUDGET_GROWTH` times per call."""
    if used <= 0:
        return size
    spent = max(time.perf_counter() - t_call, 1e-9)
    return int(max(1.0, min(CALL_SECONDS * used / spent, BUDGET_GROWTH * size, 1e8)))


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
    #: it does not checkpoint, and a continuum scene has one realisation
    takes = frozenset({"quick"})

    @classmethod
    def check_scene(cls, scene):
        if scene.layer is None:
            raise SceneError(
                "layer.height_over_a",
                "the initial layer height H_i/a (> 0) for the continuum solver",
                None,
            )
        opts = scene.engine.options
        fixed = getattr(opts, "fixed_step", None) if isinstance(opts, ContinuumOptions) else None
        if fixed is not None:
            final = float(scene.protocol.strain)
            if final / fixed > MAX_FIXED_STEPS or fixed < 1e-50:
                raise SceneError(
                    "engine.fixed_step",
                    f"a step >= {max(final / MAX_FIXED_STEPS, 1e-50):.3g} (protocol.strain = "
                    f"{final:g} in at most {MAX_FIXED_STEPS:.0e} steps)",
                    fixed,
                    f"too small to advance: it would need {final / fixed:.3g} steps",
                )

    def run(
        self,
        scene,
        hooks: Sequence[Hook] | Hook = (),
        *,
        resume: dict | None = None,
        quick: bool = False,
        member: int | None = None,
    ):
        """Run ``scene`` to ``protocol.strain`` (see :meth:`ContinuumEngine.run`).

        ``quick=True`` (tests, demos) caps the grid at 50 cells. The continuum engine does not
        checkpoint (a run of the default scene takes milliseconds), so it honours no
        ``resume``; it is deterministic, with one realisation (``member`` None or 0).
        """
        if resume is not None:
            raise SolverError("solver 'continuum' does not support resume (--resume)")
        if member not in (None, 0):
            raise SolverError(
                f"solver 'continuum' runs one realisation (member 0), got member={member!r}"
            )
        hk = hooks if isinstance(hooks, Hook) else Hooks(hooks)
        cells = min(scene.engine.options.cells, 50) if quick else None
        ContinuumEngine(scene, cells=cells).run(hk)


__all__ = ["SERIES", "ContinuumEngine", "ContinuumSolver", "initial_state"]
