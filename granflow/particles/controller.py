"""The time-step policy and the "auto" stiffness of a particle run (:class:`StepController`).

Between two kernel calls the engine (:class:`granflow.particles.solver.Simulation`) asks its
controller for the contact-time bound of the step (:meth:`StepController.contact_time`, which
also picks the spring scheme of the lubricated kernel) and, with
``particles.stiffness = "auto"``, for the stiffness that keeps the largest overlap under
``particles.max_overlap`` (:meth:`StepController.retune`). The controller's own state is the
record :attr:`StepController.tune` (:data:`TUNE_DTYPE`, kept in a state dict as ``tune``); it
reads and sets the engine's parameter record ``prm`` (``k_n, k_t, dt_c, abort``) and reads the
layer (radii, drag, springs, phase) from the engine it serves.
"""

from __future__ import annotations

import numpy as np

from granflow.particles import step_loop

#: engine.springs = "auto": the lubricated kernel integrates the springs implicitly when the
#: explicit contact-time bound (at the "auto" fraction) is below this share of the affine
#: displacement cap dmax / (gammadot 2 a_max). An implicit (ROS2) step costs several explicit
#: ones (three solves instead of two, and a stage-1 matrix whose stiffness part changes with
#: every contact, so it is refactorised often) and its length is then set by the displacement
#: limit on the non-affine velocities, a share of that cap: it pays only where the explicit
#: bound is a small share of the cap (the threshold's costs: benchmarks/README.md,
#: implicit_springs.py).
AUTO_IMPLICIT_SHARE = 1.0 / 16.0

#: "auto" stiffness: start at k = AUTO_K0 * P_ext / max_overlap, stiffen by TUNE_UP when an
#: overlap passes TUNE_HIGH * bound, soften by TUNE_DOWN after TUNE_WINDOW strain below
#: TUNE_LOW * bound; a kernel call stops early past ABORT * bound (or once the overlap grew
#: by 10 %); no new stiffening within TUNE_COOLDOWN relaxation times of the last
AUTO_K0 = 2.0
TUNE_UP, TUNE_DOWN, TUNE_DOWN_MAX = 1.5, 1.3, 4.0
TUNE_HIGH, TUNE_LOW, TUNE_ABORT = 0.8, 0.3, 0.9
TUNE_WINDOW = 0.1
TUNE_COOLDOWN = 5.0  # in contact relaxation times median(c)/k_n
#: with lubrication a softening window lasts at least this many relaxation times
#: (median(c) + 2 X_0)/k_n: a loaded contact's overlap grows on the dashpot time, and a
#: window shorter than that would soften springs whose overlaps have not yet built up
LUB_WINDOW_RELAX = 2.0

#: the "auto" stiffness controller's state (:meth:`StepController.retune`)
TUNE_DTYPE = np.dtype(
    [
        ("window_max", np.float64),  #: largest overlap of the softening window
        ("window_start", np.float64),  #: strain at which the window started
        ("record_max", np.float64),  #: largest overlap since the last record (``max_overlap``)
        ("stiffened_at", np.float64),  #: strain of the last stiffening
        ("stiffened_overlap", np.float64),  #: the overlap then (0 once below TUNE_HIGH)
    ]
)


class StepController:
    """Contact-time bound, spring scheme and "auto" stiffness of one member (module docstring).

    Parameters
    ----------
    sim : granflow.particles.solver.Simulation
        The engine it serves (its ``prm``, radii, drag coefficients, springs and phase).
    auto_fraction : float
        The contact-time fraction at which ``engine.springs = "auto"`` compares the explicit
        bound with the displacement cap (the "auto" lubricated fraction, whatever a user's
        ``engine.contact_time_fraction``, so that a smaller one does not switch the scheme).
    tune : numpy.record, optional
        A :data:`TUNE_DTYPE` record to continue from (a restored state); a zeroed one if None.

    Attributes
    ----------
    auto : bool
        ``particles.stiffness = "auto"``: :meth:`retune` changes ``k_n``.
    bound : float
        ``particles.max_overlap``.
    tune : numpy.record
        The controller's state (:data:`TUNE_DTYPE`).
    implicit_springs : bool
        The spring scheme :meth:`contact_time` chose for the lubricated kernel at this ``k_n``.
    """

    def __init__(self, sim, *, auto_fraction: float, tune=None):
        self.sim = sim
        self.auto_fraction = float(auto_fraction)
        part = sim.part
        self.auto = part.stiffness == "auto"
        self.bound = part.max_overlap
        self.tune = step_loop.record(TUNE_DTYPE) if tune is None else tune
        self.implicit_springs = False
        self._rates: dict = {}
        self._x0_median = None

    def initial_stiffness(self, J_initial: float) -> float:
        """``k_n`` a new layer starts with: ``AUTO_K0 P_ext / bound`` at ``J_initial`` with
        the "auto" stiffness, else ``particles.stiffness``."""
        if self.auto:
            return AUTO_K0 / (J_initial * self.bound)
        return float(self.sim.part.stiffness)

    def abort_overlap(self) -> float:
        """The kernels' first abort overlap (``prm.abort``): ``TUNE_ABORT`` of the bound with
        the "auto" stiffness, else none."""
        return TUNE_ABORT * self.bound if self.auto else np.inf

    def pressure_rise(self, old_P: float, new_P: float) -> None:
        """A pressure rise (a compaction step) with the "auto" stiffness, past the preparation:
        at once at least the stiffness a run starts with at this pressure, before the loaded
        wall lands on springs of the old one (else each kernel call overshoots the abort
        threshold by a step of wall travel)."""
        if self.auto and 0.0 < old_P < new_P:
            k_start = AUTO_K0 * new_P / self.bound
            if k_start > self.sim.k_n:
                self.set_stiffness(k_start)

    def new_phase(self) -> None:
        """A new phase starts its softening window at strain 0."""
        self.tune.window_max, self.tune.window_start = 0.0, 0.0

    def set_stiffness(self, k_n: float) -> None:
        """Set ``k_n`` (``k_t = k_n/2``) and the time-step bound at it. With
        ``particles.contact_damping = "relaxation_time"`` the contact dashpot ``L_c``
        (``Simulation._contact_lub``) is proportional to ``k_n``: it is evaluated from
        ``prm.k_n`` wherever the gap functions are (the kernels at every call, the lubricated
        measurement, the bounds of :meth:`contact_time` and :meth:`relaxation_time`), so it
        follows this change."""
        sim = self.sim
        prm = sim.prm
        old = prm.k_n
        if old > 0 and sim.xi.size:
            sim.xi *= old / k_n  # keep the tangential forces continuous
        prm.k_n = k_n
        prm.k_t = 0.5 * k_n
        self.contact_time()

    def contact_time(self) -> None:
        """Time-step bound ``prm.dt_c = contact_time_fraction * t_c``.

        ``t_c`` is the Heun stability limit of the stiffest isolated contact: ``c_min / k_n``
        with drag only (two small disks, rate ``2 k_n / c_min``); with lubrication
        ``2 / (k_n r)`` with ``r`` of
        :func:`granflow.particles.stepper_lubricated.contact_relaxation_rate` (springs against
        the contact's frozen-gap lubrication; a bound for the whole packing), about 4 times
        ``c_min / k_n`` with friction and 500 times without. With the relaxation-time dashpot
        (``particles.contact_damping``) the rate is that of the springs against it at the
        present ``k_n`` (the normal modes relax on ``a t_r``, so the normal bound is
        ``2 min(a) t_r``, whatever ``k_n``), and with ``particles.lubrication_shift = false``
        against the unshifted gap functions. The fraction is
        ``engine.contact_time_fraction`` ("auto": 0.25 drag-only, 0.8 lubricated). With
        implicit springs (``engine.springs``) the tangential springs do not bound the step:
        ``t_c`` is then ``2 / (k_n r_n)`` with ``r_n`` the rate of the normal spring against
        its dashpot alone (``friction=False``), about 120 times longer.

        While sheared, the step is also at most ``displacement_limit / (gammadot 2 a_max)``:
        the displacement limit then caps the affine approach of two touching disks per step as
        it caps their non-affine motion, so that an overlap grows by at most ``3 dmax`` per
        step and the kernel's abort at ``TUNE_ABORT`` of the bound (10 % of it, 0.004 a at a
        2 % bound) stops it before the bound. (Without it, a dilute layer at J ~ 1, whose
        contact time is long, would take long steps, and the affine approach of a binary
        collision within one step would overshoot the bound.)
        """
        sim = self.sim
        prm = sim.prm
        part, opts = sim.part, sim.opts
        k_n = prm.k_n
        lub = sim._lubricated_steps()
        shear = prm.shear
        cap = np.inf
        if shear > 0.0 and prm.dmax > 0.0:
            cap = prm.dmax / (shear * 2.0 * float(sim.radii.max()))
        frac = opts.contact_fraction(lub)
        self.implicit_springs = False
        # the "auto" springs compare with the affine cap at gammadot = 1 when unsheared
        ref = prm.dmax / (max(shear, 1.0) * 2.0 * float(sim.radii.max()))
        if lub:
            t_c = 2.0 / (k_n * self.lubricated_rate(tangential=part.friction > 0))
            springs = opts.springs
            # (decided on the "auto" fraction: a user's smaller fraction must not switch it)
            if springs == "implicit" or (
                springs == "auto"
                and part.friction > 0
                and self.auto_fraction * t_c < AUTO_IMPLICIT_SHARE * ref
            ):
                self.implicit_springs = True
                t_c = 2.0 / (k_n * self.lubricated_rate(tangential=False))
                frac = opts.contact_fraction(lub, implicit=True)
        else:
            t_c = float(sim.c_t.min()) / k_n
        dt = min(frac * t_c, cap)
        prm.dt_c = dt

    def lubricated_rate(self, tangential: bool) -> float:
        """``max mu_c / k_n`` of the scene's contacts, with or without the tangential springs,
        against the scene's contact dashpot and gap functions (cached: it depends on the radii,
        and with the relaxation-time dashpot on ``k_n``)."""
        sim = self.sim
        cache = self._rates
        shift, contact_lub = sim._lubrication_shift(), sim._contact_lub()
        key = (tangential, shift, contact_lub)
        if key not in cache:
            from granflow.particles.stepper_lubricated import contact_relaxation_rate

            if len(cache) > 64:  # (one entry per stiffness with the relaxation-time dashpot)
                cache.clear()
            cache[key] = contact_relaxation_rate(
                sim.radii, 0.5, tangential, continuous=shift, contact_lub=contact_lub
            )  # k_t = k_n/2
        return cache[key]

    def relaxation_time(self) -> float:
        """A typical contact relaxation time (strain units): ``median(c) / k_n``, with
        lubrication ``(median(c) + 2 X_0) / k_n`` (``X_0``: the normal dashpot of two disks of
        the median radius, :func:`granflow.particles.lubrication.contact_dashpot`, with the
        scene's contact damping: ``a k_n t_r`` with the relaxation-time dashpot, so the second
        term is then ``2 a t_r``): twice the time on which a loaded contact's overlap relaxes
        after a change of ``k_n``."""
        sim = self.sim
        c = float(np.median(sim.c_t))
        if sim._lubricated_steps():
            from granflow.particles.lubrication import contact_dashpot

            key = (sim._lubrication_shift(), sim._contact_lub())
            cached = self._x0_median
            if cached is None or cached[0] != key:
                a = float(np.median(sim.radii[: sim.layout.n_mobile]))
                x0 = float(contact_dashpot(a, a, continuous=key[0], contact_lub=key[1]))
                cached = self._x0_median = (key, x0)
            c += 2.0 * cached[1]
        return c / sim.k_n

    def retune(self, ov: float) -> None:
        """The "auto" stiffness after a kernel call whose largest overlap was ``ov``: stiffen
        when the largest overlap grows past ``TUNE_HIGH * bound`` (at once to the stiffness
        that holds the present largest force at 60 % of the bound), soften after
        ``TUNE_WINDOW`` strain below ``TUNE_LOW * bound``, and set the next call's abort
        overlap. An overlap left over from a softer spring relaxes by itself and is not
        stiffened again (``tune.stiffened_overlap``)."""
        if not self.auto:
            return
        sim = self.sim
        bound = self.bound
        t = self.tune
        t.window_max = max(t.window_max, ov)
        now = sim.strain
        high = TUNE_HIGH * bound
        if ov < high:
            t.stiffened_overlap = 0.0
        # a typical contact relaxation time (strain units), slowed by the dashpots
        relax = self.relaxation_time()
        cool = TUNE_COOLDOWN * relax
        # (a new phase restarts the clock)
        since = now - t.stiffened_at if now >= t.stiffened_at else np.inf
        # stiffen at once while the overlap grows past the last stiffening's; an overlap
        # that stays high (but does not grow) gets TUNE_COOLDOWN relaxation times first
        near = ov > TUNE_ABORT * bound
        lub = sim._lubricated_steps()
        # with lubrication a stiffened contact's overlap still creeps on for a dashpot time
        # (a delayed response, not a new load): only a 2 % growth counts below 98 % of the
        # bound, and no hard push
        creep = 1.02 if (not near or (lub and ov < 0.98 * bound)) else 1.0
        growing = ov > creep * t.stiffened_overlap or (near and since >= cool)
        if lub and ov >= 0.98 * bound and sim.out.status == step_loop.STATUS_OVERLAP:
            growing = True  # an overlap still growing at the bound: stiffen whatever it was
        # drag only: an overlap can grow by 3 dmax per step (two non-affine displacements and
        # the affine approach, both capped at the displacement limit, see contact_time); past
        # ``cap`` one more step could cross the bound: stiffen at once if it still grows, and
        # stop the kernel there
        cap = max(
            TUNE_ABORT * bound,
            bound - 3.0 * sim.prm.dmax / (2.0 * float(sim.radii.min())),
        )
        critical = not lub and ov >= cap
        if critical:  # (a loaded overlap that stays past cap: stiffened after the cooldown)
            growing = ov > t.stiffened_overlap or since >= cool
        if not lub and since < relax and ov <= min(1.02 * t.stiffened_overlap, bound):
            # within a contact relaxation time (of the present k) of the last stiffening only
            # a 2 % growth counts: the overlaps need that long to answer it; pushes on any
            # growth ran k away (x4 per one-step kernel call past the cap) to dt ~ 1e-9
            growing = False
        window = max(TUNE_WINDOW, LUB_WINDOW_RELAX * relax) if lub else TUNE_WINDOW
        if ov > high and growing:
            target = ov
            if lub and t.stiffened_overlap > 0.0 and 0.0 < since < np.inf:
                # the overlap the present load would reach: it grows on the dashpot time
                # relax/2 at the rate seen since the last stiffening
                target += max(ov - t.stiffened_overlap, 0.0) / since * 0.5 * relax
            factor = min(4.0, max(TUNE_UP, target / (0.6 * bound)))
            if (near or critical) and not lub:  # still growing at the bound: a hard push
                factor = 4.0
            self.set_stiffness(sim.k_n * factor)
            t.window_max, t.window_start, t.stiffened_at, t.stiffened_overlap = 0.0, now, now, ov
        elif sim.strain - t.window_start >= window:
            if t.window_max < TUNE_LOW * bound:
                # soften towards the stiffness holding the window's largest overlap at 60 %
                factor = max(1.0 / TUNE_DOWN_MAX, t.window_max / (0.6 * bound))
                self.set_stiffness(sim.k_n * min(factor, 1.0 / TUNE_DOWN))
            t.window_max, t.window_start = 0.0, sim.strain
        # stop the kernel early when the overlap nears the bound (or, past it, keeps growing)
        abort = max(TUNE_ABORT * bound, min(0.98 * bound, 1.1 * ov), 1.01 * ov)
        if lub and ov < bound:  # the dashpot-delayed growth stops at the bound itself
            abort = min(abort, bound)
        if not lub:
            abort = min(abort, cap)
        sim.prm.abort = abort
