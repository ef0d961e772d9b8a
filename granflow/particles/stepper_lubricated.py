"""Heun steps of the lubricated dynamics: the twin of :func:`granflow.particles.stepper.advance`.

The same stages and arrays as the drag-only kernel (contact forces, velocity solve, top wall,
tangential-spring rates; Euler predictor, trapezoidal corrector), with the velocity solve
replaced by :func:`granflow.particles.lubricated_solve.solve_lubricated`: Stokes drag plus the
regularised pair lubrication (dashpots in contact) in one sparse SPD system whose last unknown
is the top wall's vertical velocity (paper appendix A), so the wall is coupled to the bulk by
lubrication and force-free at every stage by construction. Contact springs stay explicit (as in
Mari et al. 2014); the wall's own drag ``kappa l_x`` is in the system.

Top wall without resistance: with ``kappa = 0`` and no lubricated neighbour the wall row would
be empty; a negligible drag keeps the system definite and the wall displacement per step is then
capped at the displacement limit, as on the drag-only path (``out.capped`` counts it). With
``kappa > 0`` a wall moving faster than the displacement limit shortens the step instead.

Time step: as on the drag-only path (displacement limit, the caller's contact-time bound
``prm.dt_c``), but the engine sets ``prm.dt_c`` from the contact relaxation *with* lubrication
(:func:`contact_relaxation_rate`): every contact carries its frozen-gap lubrication (the
dashpot), so the explicit springs relax much more slowly than against the Stokes drag alone.
With LF_DEM's contact damping (``particles.contact_damping = "relaxation_time"``) the normal
dashpot is the much weaker ``a k_n t_r`` (:func:`granflow.particles.lubrication.
contact_squeeze_function`): the normal modes then relax on ``a t_r`` whatever ``k_n``, and the
bound follows (the kernels take the squeeze function in contact, ``contact_lub``, as an
argument; :class:`LubricatedStepper` evaluates it from ``k_n`` at every call).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from granflow.errors import SceneError, SolverError
from granflow.particles import forces, stepper_implicit
from granflow.particles.lubricated_solve import solve_lubricated
from granflow.particles.lubrication import (
    DELTA,
    FROZEN_CONTACT,
    GAP_CUTOFF,
    contact_squeeze_function,
    pair_resistance,
)
from granflow.particles.resistance import LubricatedSystem
from granflow.particles.step_loop import (  # noqa: F401  (FREE_WALL_DRAG: the engine's name)
    FREE_WALL_DRAG,
    STATUS_SOLVE_FAILED,
    no_correction,
    parameters,
    run_steps,
    top_wall_force,
    wall_drag,
)


def contact_relaxation_rate(
    radii,
    kt_over_kn: float = 0.5,
    friction: bool = True,
    *,
    delta: float = DELTA,
    gap_cutoff: float = GAP_CUTOFF,
    continuous: bool = True,
    contact_lub: float = FROZEN_CONTACT,
) -> float:
    """Largest relaxation rate of a lubricated contact, per unit ``k_n`` (units ``1/(eta_f a)``).

    For a pair in contact the explicit springs (normal ``k_n``, tangential ``k_t``) relax
    against the pair's lubrication frozen at zero gap (squeeze ``~ 1/delta``: the normal
    dashpot; shear and rotation ``~ ln(1/delta)``): the rate is the largest eigenvalue
    ``mu_c`` of ``K_c v = mu R_c v`` on the 6 velocities of the pair (``K_c``: the spring
    matrix ``k_n b_n b_n^T + k_t b_t b_t^T`` over the normal and the tangential slip
    velocities; ``R_c``: :func:`granflow.particles.lubrication.pair_resistance` at contact,
    restricted to its range, which holds every mode the springs see). Since ``R`` of the whole
    layer is at least the sum of its contact blocks (drag and the other pairs only add to it)
    and ``K`` is the sum of the ``K_c``, every linearised contact mode of the packing relaxes
    at most at ``max_c mu_c`` (Rayleigh quotients), a bound of the stiffest mode with any
    number of contacts per disk. The Heun step is then stable for ``dt < 2 / max mu_c``.

    Returns ``max mu_c / k_n`` over every pair of the distinct radii in ``radii`` (walls
    included). With friction the tangential spring against the ``ln(1/delta)`` shear and
    rotation resistances sets it (about 0.031 for two small disks at size ratio 1.4, versus
    2.6e-4 for the normal spring against its dashpot); ``friction=False`` keeps the normal
    spring only.

    ``delta, gap_cutoff, continuous, contact_lub``: the gap functions of the engine
    (:func:`granflow.particles.lubrication.gap_functions`). With the relaxation-time dashpot
    (``contact_lub = L_c = 4 k_n t_r / (6 pi)``, proportional to ``k_n``) the normal rate is
    ``(a_i + a_j)^3 / (8 a_i^2 a_j^2 t_r)`` whatever ``k_n`` (``1 / (a t_r)`` for equal disks), so
    the value returned (per unit ``k_n``) holds for the ``k_n`` of that ``L_c`` only.
    """
    sizes = np.unique(np.round(np.asarray(radii, dtype=float), 12))
    best = 0.0
    for p, ai in enumerate(sizes):
        for aj in sizes[p:]:
            s = ai + aj
            R = pair_resistance(
                ai,
                aj,
                s,
                0.0,
                delta=delta,
                gap_cutoff=gap_cutoff,
                continuous=continuous,
                contact_lub=contact_lub,
            )
            bn = np.array([-1.0, 0.0, 0.0, 1.0, 0.0, 0.0])  # n = x: overlap rate
            bt = np.array([0.0, -1.0, -ai, 0.0, 1.0, -aj])  # slip rate along t = y
            K = np.outer(bn, bn)
            if friction:
                K += kt_over_kn * np.outer(bt, bt)
            w, V = np.linalg.eigh(R)
            V = V[:, w > 1e-12 * w.max()]  # the range of R (its null space: rigid motions)
            Rr = V.T @ R @ V
            Kr = V.T @ K @ V
            L = np.linalg.cholesky(Rr)
            Li = np.linalg.inv(L)
            best = max(best, float(np.linalg.eigvalsh(Li @ Kr @ Li.T)[-1]))
    return best


@njit(inline="always")
def _stage(pair_forces, s, pos, xi, H, vel, om, aux):
    """Contact forces and the lubricated solve at one state: ``(overlap, vmax, vy, Fw, ok)``."""
    state, contact_lub, kappa_eff = aux
    p = s.par
    ov = pair_forces(pos, s.radii, s.pairs, xi, p.width, p.k_n, p.k_t, p.mu, s.force, s.torque,
                     s.fpair)  # fmt: skip
    fw = top_wall_force(s.fpair, s.top_pairs)
    vmax, vy, status = solve_lubricated(
        s.force, s.torque, pos, s.radii, s.pairs, p.width, s.c_t, s.c_r, s.n_mobile,
        s.top_start, p.shear, p.shear * H, fw - p.P_lx, kappa_eff, state, vel, om, contact_lub,
    )  # fmt: skip
    return ov, vmax, vy, fw, status == 0


@njit(inline="always")
def first_stage(pair_forces, s, aux, H0, remaining, worst, out):
    """``first`` of the lubricated Heun step: the solve at the state, the step from its
    velocities (a resisted top wall faster than the displacement limit shortens it, a free one
    is capped). ``aux = (state, contact_lub, wall drag)``: the solve state, the squeeze
    function in contact, :func:`~granflow.particles.step_loop.wall_drag`."""
    p = s.par
    ov, vmax, vy0, Fw, ok = _stage(pair_forces, s, s.pos, s.xi, H0, s.vel0, s.om0, aux)
    if not ok:
        return False, 0.0, False, 0.0, Fw, worst
    worst = max(worst, ov)
    dmax = p.dmax
    dt = p.dt_c
    if vmax * dt > dmax:
        dt = dmax / vmax
    capped = False
    if abs(vy0) * dt > dmax:
        if p.kappa_lx > 0.0:
            dt = 0.999 * dmax / abs(vy0)
        else:
            vy0 = math.copysign(dmax / dt, vy0)
            capped = True
    last = dt >= remaining
    if last:
        dt = remaining
    if capped:
        out.capped += 1
    out.F_w = Fw
    out.K_w = 0.0
    out.G = 0.0
    out.v_y = vy0
    return True, dt, last, vy0, Fw, worst


@njit(inline="always")
def second_stage(pair_forces, s, aux, H1, dt, worst):
    """``second`` of the lubricated Heun step: the solve at the predicted state."""
    ov, _, vy1, _, ok = _stage(pair_forces, s, s.pos1, s.xi1, H1, s.vel1, s.om1, aux)
    if not ok:
        return False, 0.0, worst
    worst = max(worst, ov)
    if abs(vy1) * dt > s.par.dmax and s.par.kappa_lx <= 0.0:
        vy1 = math.copysign(s.par.dmax / dt, vy1)
    return True, vy1, worst


@njit(cache=True, nogil=True)
def advance_lubricated_frictional(
    layer, wall, prm, strain_goal, max_steps, out, lub_state, contact_lub=-1.0
):
    """Lubricated Heun steps (:func:`~granflow.particles.step_loop.run_steps`) with
    Cundall–Strack friction; arguments as the drag-only kernel's, plus ``lub_state``
    (:meth:`~granflow.particles.resistance.LubricatedSystem.numba_state` of the layer's pair
    list) and ``contact_lub``, the squeeze function in contact at this call's ``k_n`` (negative:
    the lubrication frozen at zero gap; :func:`granflow.particles.lubrication.gap_functions`). A
    failed solve stops the loop with ``out.status = STATUS_SOLVE_FAILED``."""
    run_steps(
        first_stage, second_stage, no_correction,
        forces.pair_forces_frictional, forces.spring_rates_frictional,
        layer, wall, prm, strain_goal, max_steps, out,
        (lub_state, contact_lub, wall_drag(parameters(prm).kappa_lx, layer.c_t, layer.n_mobile)),
    )  # fmt: skip


@njit(cache=True, nogil=True)
def advance_lubricated_frictionless(
    layer, wall, prm, strain_goal, max_steps, out, lub_state, contact_lub=-1.0
):
    """:func:`advance_lubricated_frictional` with normal springs only."""
    run_steps(
        first_stage, second_stage, no_correction,
        forces.pair_forces_frictionless, forces.spring_rates_none,
        layer, wall, prm, strain_goal, max_steps, out,
        (lub_state, contact_lub, wall_drag(parameters(prm).kappa_lx, layer.c_t, layer.n_mobile)),
    )  # fmt: skip


class LubricatedStepper:
    """Python side of the lubricated kernels: the solve state of the current pair list.

    ``advance(*args)`` takes exactly the arguments of :func:`stepper.advance` (so the engine's
    call site only chooses the function) and rebuilds the numba solve state whenever the pair
    list changed (a new array from the engine's rebuild). Raises :class:`SolverError` when a
    solve fails. ``implicit=True``: the contact springs are implicit
    (:mod:`granflow.particles.stepper_implicit`, two solve states); else the Heun kernel here.

    Contact model: ``continuous`` (in ``options``, for :class:`LubricatedSystem`: the shifted gap
    functions, ``particles.lubrication_shift``) and ``contact_relaxation_time`` (None, the
    default: the lubrication frozen at zero gap is the contact dashpot; a time ``t_r``: LF_DEM's
    normal dashpot, ``particles.contact_damping = "relaxation_time"``), both changeable with
    :meth:`set_contact_model`. The squeeze function in contact is evaluated from the ``k_n`` of
    ``prm`` at every :meth:`advance` (:attr:`contact_lub`), so it follows every change of the
    stiffness.
    """

    def __init__(
        self,
        n_mobile: int,
        top_start: int,
        n_total: int,
        *,
        implicit: bool = False,
        contact_relaxation_time: float | None = None,
        **options,
    ):
        self._implicit_kernels = (
            stepper_implicit.advance_implicit_frictional,
            stepper_implicit.advance_implicit_frictionless,
        )
        self._default_gamma = stepper_implicit.GAMMA
        self.system = LubricatedSystem(n_mobile, top_start, n_total, **options)
        self.implicit = bool(implicit)
        self.gamma = None  # ROS2's gamma; None: stepper_implicit.GAMMA
        self._pairs = None
        self.state = None
        self.state_m = None
        self.contact_relaxation_time = None
        self.set_contact_model(self.system.continuous, contact_relaxation_time)

    def set_contact_model(self, continuous: bool, contact_relaxation_time: float | None) -> None:
        """Use these gap functions from the next :meth:`advance` on (class docstring): the
        solve states held are updated in place (their ``prm.continuous``), so that a stepper
        built without them (a restored checkpoint's) runs the scene's model."""
        if contact_relaxation_time is not None and not float(contact_relaxation_time) > 0.0:
            raise ValueError(f"contact_relaxation_time must be > 0, got {contact_relaxation_time}")
        self.system.continuous = bool(continuous)
        self.contact_relaxation_time = (
            None if contact_relaxation_time is None else float(contact_relaxation_time)
        )
        for state in (self.state, self.state_m):
            if state is not None:
                state.prm.continuous = self.system.continuous

    def contact_lub(self, k_n: float) -> float:
        """The squeeze function in contact at the stiffness ``k_n``
        (:func:`granflow.particles.lubrication.contact_squeeze_function`)."""
        return contact_squeeze_function(k_n, self.contact_relaxation_time)

    @staticmethod
    def required_reach(radii) -> float:
        """Centre distance up to which pairs must be listed: ``(1 + xi_c/2) 2 a_max``."""
        return (1.0 + GAP_CUTOFF / 2.0) * 2.0 * float(np.max(radii))

    def advance(self, pair_forces, spring_rates, layer, wall, prm, strain_goal, max_steps, out):
        """:func:`stepper.advance`'s signature; the contact law is picked by ``pair_forces``."""
        pairs, radii = layer.pairs, layer.radii
        args = (layer, wall, prm, strain_goal, max_steps, out)
        need = self.required_reach(radii)
        if prm.reach + prm.skin < need:
            skin = prm.skin
            raise SceneError(
                "engine.skin",
                f"a neighbour-list skin >= {need - prm.reach:.3g} a with lubrication (the "
                f"pairs must reach 1.25 (a_i + a_j) = {need:.3g} a)",
                float(skin),
            )
        if self.state is None or pairs is not self._pairs:
            self.state = self.system.numba_state(pairs)
            self.state_m = None
            self._pairs = pairs
        if self.implicit and self.state_m is None:
            self.state_m = self.system.numba_state(pairs)
        frictional = pair_forces is forces.pair_forces_frictional
        contact_lub = self.contact_lub(prm.k_n)
        self.system.contact_lub = contact_lub  # (the object layer's solve, if used, agrees)
        if self.implicit:
            kernel = self._implicit_kernels[0 if frictional else 1]
            gamma = self._default_gamma if self.gamma is None else float(self.gamma)
            kernel(*args, self.state, self.state_m, gamma, contact_lub)
        elif frictional:
            advance_lubricated_frictional(*args, self.state, contact_lub)
        else:
            advance_lubricated_frictionless(*args, self.state, contact_lub)
        if out.status == STATUS_SOLVE_FAILED:
            raise SolverError(
                "lubricated velocity solve failed (resistance matrix not positive definite or "
                f"residual too large) at strain {out.strain:.6g}"
            )
