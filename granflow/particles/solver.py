"""The particle (DEM) engine: preparation, pre-shear, the step in ``J_ext``, records.

A run of one member: random insertion of shrunk bidisperse disks between two rough walls of
frozen disks set for the area fraction ``phi_SS(J_initial)`` of the scene's rheology (at most
0.8), growth of the disks to full size (no shear, no friction, walls fixed: a compression
of a dilute layer under ``P_ext`` would take a drag-limited consolidation time), then the
compression and pre-shear at ``J_initial`` for ``particles.preshear_strain`` with the top
wall free under ``P_ext = 1/J_initial``, then the schedule ``J_ext(strain)`` from strain 0
(just after the step) to ``protocol.strain``. Engine units: see
:mod:`granflow.particles.config`.

:class:`Simulation` holds one member's state and advances it; :class:`ParticleSolver` is the
registered solver (``engine.solver = "particles"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from granflow.errors import SceneError, SolverError
from granflow.hooks import SERIES, Hooks, ProfileRecord, RunInfo
from granflow.particles import cells, forces, measure, stepper, wall_stress
from granflow.particles.config import LUBRICATED_CONTACT_FRACTION, ParticleOptions, ParticleSection
from granflow.particles.lubricated_solve import SolveState
from granflow.particles.packing import Layout, initial_state
from granflow.particles.snapshots import particle_snapshot
from granflow.solvers import Solver

#: extra series of the particle engine (beside :data:`granflow.hooks.SERIES`)
EXTRA_SERIES = (
    "max_overlap",
    "dt",
    "stiffness",
    "Pp_top_over_Pext",
    "wall_velocity",
    "tau_virial_over_Pext",
    "tau_top_pairs_over_Pext",
    "tau_bottom_over_Pext",
)
EXTRA_UNITS = {
    "tau_virial_over_Pext": "dimensionless",  # depth-averaged stresslet shear stress / P_ext
    "tau_top_pairs_over_Pext": "dimensionless",  # pair forces on the top-wall disks / P_ext
    "tau_bottom_over_Pext": "dimensionless",  # pair forces on the bottom-wall disks / P_ext
    "max_overlap": "dimensionless",  # largest overlap / pair mean diameter since last record
    "dt": "1/shear_rate",
    "stiffness": "fluid_viscosity*shear_rate",
    "Pp_top_over_Pext": "dimensionless",
    "wall_velocity": "mean_radius*shear_rate",
}

PHASE_COMPRESS, PHASE_PRESHEAR, PHASE_RUN = 0, 1, 2
#: the phases' names for the progress hooks (:attr:`granflow.hooks.RunInfo.phases`)
PHASE_NAMES = {PHASE_COMPRESS: "prepare", PHASE_PRESHEAR: "pre-shear", PHASE_RUN: "run"}
#: records of the pre-shear (``preshear/``): about this many over its strain, each at the first
#: kernel return past its strain (between kernel calls: the trajectory is not changed)
PRESHEAR_RECORDS = 100

#: preparation: displacement limit factor, growth target (largest area fraction), growth
#: increment of the radii, relaxation per increment (in contact times c_min/k_n)
COMPRESS_DMAX_FACTOR = 10.0
GROW_PHI_MAX = 0.8
GROW_STEP = 0.005
GROW_RELAX = 5.0
GROW_FINAL_RELAX = 20.0  # the last increment relaxes this many times longer

#: steps of one kernel call at most (between calls the Python loop checks the stop flag,
#: retunes the stiffness and rebuilds the pair list)
STEPS_PER_CALL = 200_000

#: the kernel records of a state dict (kept as flat float arrays, :func:`stepper.to_array`;
#: the controller's ``tune`` likewise)
RECORDS = {
    "wall": stepper.WALL_DTYPE,
    "prm": stepper.PARAM_DTYPE,
    "out": stepper.OUT_DTYPE,
}

#: fields of :meth:`~granflow.particles.resistance.LubricatedSystem.numba_state` (a
#: :class:`~granflow.particles.lubricated_solve.SolveState`) a checkpoint keeps, by name (keys
#: ``lub_<field>``, ``lubm_<field>``): all of them (the kernels change the block factorisation's
#: rows ``li``, blocks ``lx`` and ``dfac``, the matrix values, the right-hand side, the last
#: solution and the counters; the rest is checked for its shape). A checkpoint of an older
#: granflow (keys by position, of the scalar factorisation) restores without its warm state: its
#: run goes on from a cold factorisation.
WARM_SLOTS = SolveState._fields


class Simulation:
    """One member of a particle run: its state, the stepping loop and the measurements.

    Parameters
    ----------
    scene : granflow.scene.Scene
        A scene with ``engine.solver = "particles"``.
    member : int
        Realisation index; the insertion uses ``particles.seed + member``.
    """

    def __init__(self, scene, member: int = 0, *, _state: dict | None = None):
        self.scene = scene
        self.member = int(member)
        self.stop = None  # a threading.Event that stops advance_to (run_members' Ctrl-C)
        self.on_return = None  # called after every kernel return (run_member's checkpoints)
        self.events_done = 0  # run-phase events (records, profiles, ...) already handled
        part: ParticleSection = scene.particles
        radii_pair = scene.suspension.radii
        # engine.skin "auto": its value for this scene (with lubrication the list is longer)
        opts: ParticleOptions = scene.engine.options.resolved(part.lubrication, max(radii_pair))
        self.part, self.opts = part, opts
        self.cutoff = 2.0 * max(radii_pair)
        self.pair_forces, self.spring_rates = forces.make_pair_forces(part.friction > 0)
        self.drag = scene.drag
        from granflow.particles.controller import StepController

        # the time-step bound, the spring scheme and the stiffness
        self.control = StepController(self, auto_fraction=LUBRICATED_CONTACT_FRACTION)
        if _state is None:
            width = part.box_width(radii_pair, scene.rheology.phi_c)
            phi_t = min(GROW_PHI_MAX, float(scene.rheology.phi_ss(scene.protocol.J_initial)))
            layout, radii, pos, top_base, H, shrink = initial_state(
                part.count,
                width,
                radii_pair,
                part.large_area_share,
                part.seed + self.member,
                scene.walls.top,
                scene.walls.bottom,
                phi_target=phi_t,
            )
            self.shrink = shrink
            radii[: layout.n_mobile] *= shrink  # grown to full size by compress()
            self.layout, self.radii, self.pos, self.top_base = layout, radii, pos, top_base
            self.wall = stepper.record(stepper.WALL_DTYPE, H=H)
            self.prm = stepper.record(stepper.PARAM_DTYPE)
            self.phase = PHASE_COMPRESS
            self.out = stepper.record(stepper.OUT_DTYPE)
            self.pairs = np.zeros((0, 2), np.int64)
            self.xi = np.zeros((0, 2))
            self._setup_constants()
            self.c_t, self.c_r = self._drag_coefficients(None)
            self.control.set_stiffness(self.control.initial_stiffness(scene.protocol.J_initial))
            self.rebuild()
        else:
            self._load(_state)

    # ------------------------------------------------------------------ set-up and state

    def _setup_constants(self):
        lay = self.layout
        width = lay.width
        r_top = self.radii[lay.top_start :]
        self.kappa = float(self.scene.walls.top.particle_kappa(float(r_top.sum()) / width))
        self.prm.width = width
        self.prm.mu = self.part.friction
        self.prm.kappa = self.kappa
        self.prm.skin = self.opts.skin
        self.prm.reach = self.cutoff
        self.prm.abort = self.control.abort_overlap()

    def _drag_coefficients(self, local_phi):
        r = self.radii[: self.layout.n_mobile]
        c_t, c_r = self.drag.particle_coefficients(r, local_phi)
        return np.ascontiguousarray(c_t, float), np.ascontiguousarray(c_r, float)

    def _lubricated_steps(self) -> bool:
        """Whether the lubricated kernel runs now (lubrication on, past the preparation)."""
        return bool(self.part.lubrication) and self.phase != PHASE_COMPRESS

    def _contact_relaxation_time(self) -> float | None:
        """``t_r`` of the relaxation-time contact dashpot, None for the frozen lubrication
        (``particles.contact_damping``)."""
        part = self.part
        if part.contact_damping == "relaxation_time":
            return float(part.contact_relaxation_time)
        return None

    def _lubrication_shift(self) -> bool:
        """``particles.lubrication_shift``: the gap functions shifted to vanish at the cut-off."""
        return bool(self.part.lubrication_shift)

    def _contact_lub(self) -> float:
        """The squeeze gap function in contact at the present ``k_n``
        (:func:`granflow.particles.lubrication.contact_squeeze_function`; negative for the
        lubrication frozen at zero gap)."""
        from granflow.particles.lubrication import contact_squeeze_function

        return contact_squeeze_function(self.k_n, self._contact_relaxation_time())

    @property
    def k_n(self) -> float:
        return float(self.prm.k_n)

    @property
    def H(self) -> float:
        return float(self.wall.H)

    @property
    def strain(self) -> float:
        """Strain (time, in compression) within the current phase."""
        return float(self.out.strain)

    def layer(self) -> stepper.Layer:
        """The kernels' view of the layer (:class:`~granflow.particles.step_loop.Layer`): the
        present arrays, which a kernel call updates in place."""
        lay = self.layout
        return stepper.Layer(
            self.pos, self.radii, self.c_t, self.c_r, lay.n_mobile, lay.top_start, self.top_base,
            self.pairs, self.top_pairs, self.xi, self.na,
        )  # fmt: skip

    def rebuild(self):
        """New pair list (springs carried over), reset the displacement tracking, and the
        local-phi drag coefficients when the drag law asks for them."""
        lay = self.layout
        stepper.set_top_wall(
            self.pos, lay.top_start, self.top_base, self.wall.offset, self.H, lay.width
        )
        new = cells.neighbour_pairs(self.pos, lay.n_mobile, lay.width, self.cutoff + self.opts.skin)
        self.xi = cells.carry_springs(self.pairs, self.xi, new, lay.n_total)
        self.pairs = new
        self.top_pairs = cells.top_wall_pairs(new, lay.top_start)
        self.na = np.zeros((lay.n_total, 2))
        self.wall.strain_since_build = 0.0
        self.wall.na_y = 0.0
        if self.drag.needs_local_phi:
            phi = forces.local_area_fraction(
                self.pos, self.radii, self.pairs, lay.n_mobile, lay.width, self.cutoff
            )
            self.c_t, self.c_r = self._drag_coefficients(phi)
            self.control.contact_time()

    def checkpoint_state(self) -> dict[str, np.ndarray]:
        """:meth:`state_dict` at a restart point (the run goes on unchanged: a checkpoint
        changes nothing in the trajectory)."""
        return self.state_dict()

    def _warm_state(self) -> dict[str, np.ndarray]:
        """The lubricated solve's warm state (its last factorisation, used as the CG
        preconditioner, and its last solution and counters) while it belongs to the present
        pair list: the solution depends on it at round-off, so a resumed run needs it to take
        the same steps bit-for-bit. Empty when there is none (a new pair list starts cold in
        the run that goes on as in a resumed one)."""
        lub = getattr(self, "_lubricated", None)
        if lub is None or lub.state is None or lub._pairs is not self.pairs:
            return {}
        out = {}
        for tag, st in (("lub", lub.state), ("lubm", lub.state_m)):
            if st is None:
                continue
            for name in WARM_SLOTS:
                field = getattr(st, name)
                if isinstance(field, np.record):
                    out[f"{tag}_{name}"] = stepper.to_array(field)
                else:
                    out[f"{tag}_{name}"] = np.array(field, copy=True)
        return out

    def _restore_warm(self, st) -> None:
        if not all(f"lub_{name}" in st for name in WARM_SLOTS):
            return
        from granflow.particles.stepper_lubricated import LubricatedStepper

        lay = self.layout
        lub = LubricatedStepper(lay.n_mobile, lay.top_start, lay.n_total)
        for tag in ("lub", "lubm"):
            if not all(f"{tag}_{name}" in st for name in WARM_SLOTS):
                continue
            fresh = lub.system.numba_state(self.pairs)._asdict()
            for name in WARM_SLOTS:
                if isinstance(fresh[name], np.record):
                    fresh[name] = stepper.from_array(fresh[name].dtype, st[f"{tag}_{name}"])
                    continue
                saved = np.asarray(st[f"{tag}_{name}"], dtype=fresh[name].dtype)
                if saved.shape != fresh[name].shape:
                    return  # not this pair list's: start cold
                fresh[name][...] = saved
            if tag == "lub":
                lub.state = SolveState(**fresh)
            else:
                lub.state_m = SolveState(**fresh)
        lub._pairs = self.pairs
        self._lubricated = lub

    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything needed to continue bit-for-bit (plain numpy arrays), the lubricated
        solve's warm state included (:meth:`_warm_state`)."""
        lay = self.layout
        return {
            **self._warm_state(),
            "events_done": np.array(self.events_done),
            "member": np.array(self.member),
            "phase": np.array(self.phase),
            "layout": np.array([lay.n_mobile, lay.n_bottom, lay.n_top]),
            "width": np.array(lay.width),
            "radii": self.radii.copy(),
            "pos": self.pos.copy(),
            "top_base_x": self.top_base.copy(),
            "wall": stepper.to_array(self.wall),
            "prm": stepper.to_array(self.prm),
            "out": stepper.to_array(self.out),
            "tune": stepper.to_array(self.control.tune),
            "pairs": self.pairs.copy(),
            "xi": self.xi.copy(),
            "na": self.na.copy(),
            "c_t": self.c_t.copy(),
            "c_r": self.c_r.copy(),
        }

    def _load(self, st):
        self.member = int(st["member"])
        self.phase = int(st["phase"])
        nm, nb, nt = (int(v) for v in st["layout"])
        self.layout = Layout(nm, nb, nt, float(st["width"]))
        for key in ("radii", "pos", "xi", "na", "c_t", "c_r"):
            setattr(self, key, np.array(st[key], dtype=float))
        for key, dtype in RECORDS.items():
            setattr(self, key, stepper.from_array(dtype, st[key]))
        from granflow.particles.controller import TUNE_DTYPE

        self.control.tune = stepper.from_array(TUNE_DTYPE, st["tune"])
        self.top_base = np.array(st["top_base_x"], dtype=float)
        self.pairs = np.array(st["pairs"], dtype=np.int64).reshape(-1, 2)
        self.xi = self.xi.reshape(-1, 2)
        self.top_pairs = cells.top_wall_pairs(self.pairs, self.layout.top_start)
        lay = self.layout
        r_top = self.radii[lay.top_start :]
        self.kappa = float(self.scene.walls.top.particle_kappa(float(r_top.sum()) / lay.width))
        self.events_done = int(st["events_done"]) if "events_done" in st else -1
        self._restore_warm(st)

    @classmethod
    def from_state(cls, scene, state: dict) -> Simulation:
        """A simulation continuing from :meth:`state_dict` (bit-for-bit)."""
        return cls(scene, int(state["member"]), _state=state)

    @classmethod
    def branch(cls, scene, state: dict, member: int = 0, source: str = "") -> Simulation:
        """A new run of ``scene`` starting from a kept state of another run (``source`` names
        it in messages): the disks, walls, springs and solve state of ``state`` with this
        scene's contact model, stiffness, friction, drag, top-wall resistance and numerics,
        about to pre-shear for this scene's ``particles.preshear_strain`` at ``J_initial``
        (0: the step comes at once).

        The geometry must be the source's: ``particles.count``, the box width and the size
        ratio are checked against the state (a clear :class:`SceneError` naming the key).
        With the source's own settings and no pre-shear the branch continues the source run
        bit-for-bit, so a branch differs from its source only by what its scene changes.
        A fixed ``particles.stiffness`` replaces the state's ``k_n`` (tangential forces kept
        continuous, normal ones follow the overlaps: pre-shear a few strain to let the layer
        settle at the new stiffness); ``"auto"`` keeps the state's and retunes from there.
        """
        sim = cls(scene, member, _state=state)
        part = scene.particles
        lay = sim.layout
        where = f" (the state {source})" if source else ""
        if lay.n_mobile != part.count:
            raise SceneError(
                "particles.count",
                f"the {lay.n_mobile} mobile disks of the state branched from{where}",
                part.count,
            )
        width = part.box_width(scene.suspension.radii, scene.rheology.phi_c)
        if abs(width - lay.width) > 1e-9 * lay.width:
            key = "particles." + ("aspect_ratio" if part.aspect_ratio else "width_over_a")
            raise SceneError(key, f"the box width {lay.width:.6g} a of the state{where}", width)
        radii = np.unique(np.round(sim.radii[: lay.n_mobile], 12))
        want = np.round(np.array(scene.suspension.radii), 12)
        if radii.size > 2 or not np.all(np.isin(radii, want)):
            raise SceneError(
                "suspension.size_ratio",
                f"the radii {', '.join(f'{r:.6g}' for r in radii)} a of the state{where}",
                scene.suspension.size_ratio,
            )
        sim.member = int(member)
        sim.events_done = 0
        sim.prm.mu = part.friction
        if part.friction == 0.0:
            sim.xi[...] = 0.0
        sim.prm.kappa = sim.kappa
        sim.prm.abort = sim.control.abort_overlap()
        if sim.drag.needs_local_phi:
            phi = forces.local_area_fraction(
                sim.pos, sim.radii, sim.pairs, lay.n_mobile, lay.width, sim.cutoff
            )
            sim.c_t, sim.c_r = sim._drag_coefficients(phi)
        else:
            sim.c_t, sim.c_r = sim._drag_coefficients(None)
        if not sim.control.auto and float(part.stiffness) != sim.k_n:
            sim.control.set_stiffness(float(part.stiffness))
        if not part.lubrication:
            sim._lubricated = None
        sim.start_phase(PHASE_PRESHEAR)
        sim.control.contact_time()
        return sim

    # ------------------------------------------------------------------ stepping

    def advance_to(self, goal: float, J_ext: float, shear: float = 1.0, dmax=None, pressure=None):
        """Advance the current phase to strain (time) ``goal`` at constant ``J_ext``
        (``pressure`` overrides ``P_ext = 1/J_ext`` on the top wall)."""
        old_P = self.prm.P_ext
        new_P = 1.0 / J_ext if pressure is None else pressure
        self.prm.P_ext = new_P
        if self.phase != PHASE_COMPRESS:
            self.control.pressure_rise(old_P, new_P)
        self.prm.shear = shear
        self.prm.dmax = self.part.displacement_limit if dmax is None else dmax
        self.control.contact_time()  # its affine cap depends on the shear and the limit
        lay = self.layout
        kernel = stepper.advance
        # the lubricated twin, same arguments (the preparation by disk growth stays
        # drag-only: it is not the physics and the dashpots would only slow its relaxation)
        # pair-list validity (the kernels' rebuild test): for the contacts (reach 2 a_max,
        # margin engine.skin) or, lubricated, for every pair within the lubrication cut-off
        # (reach 1.25 (a_i + a_j), margin what the list radius 2 a_max + skin leaves beyond it)
        self.prm.reach = self.cutoff
        self.prm.skin = self.opts.skin
        if self.part.lubrication and self.phase != PHASE_COMPRESS:
            from granflow.particles.stepper_lubricated import LubricatedStepper

            t_r, shift = self._contact_relaxation_time(), self._lubrication_shift()
            if getattr(self, "_lubricated", None) is None:
                self._lubricated = LubricatedStepper(
                    lay.n_mobile, lay.top_start, lay.n_total, continuous=shift,
                    contact_relaxation_time=t_r,
                )  # fmt: skip
            # (a stepper restored from a checkpoint, or a branch's, runs this scene's model)
            self._lubricated.set_contact_model(shift, t_r)
            kernel = self._lubricated.advance
            reach = LubricatedStepper.required_reach(self.radii)
            self.prm.reach = reach
            self.prm.skin = self.cutoff + self.opts.skin - reach
        stop = self.stop
        while self.out.strain < goal:
            if stop is not None and stop.is_set():  # another thread took Ctrl-C
                raise KeyboardInterrupt
            if kernel is not stepper.advance:  # the scheme contact_time chose at this k_n
                self._lubricated.implicit = self.control.implicit_springs
            self.call_kernel(kernel, goal)
            if not (np.isfinite(self.wall.H) and np.isfinite(self.out.dt)):
                raise SolverError(
                    f"particle run diverged at strain {self.strain:.6g} (phase {self.phase})"
                )
            ov = float(self.out.overlap)
            tune = self.control.tune
            tune.record_max = max(tune.record_max, ov)
            self.control.retune(ov)
            if self.out.status in (stepper.STATUS_REBUILD, stepper.STATUS_OVERLAP):
                self.rebuild()
            if self.on_return is not None and self.out.strain < goal:
                self.on_return(self)  # between two kernel calls: a state like any other

    def call_kernel(self, kernel, goal: float) -> None:
        """One call of a step kernel (``stepper.advance`` or a lubricated stepper's
        ``advance``) on this layer towards strain ``goal``, at most :data:`STEPS_PER_CALL`
        steps; ``out.status`` says why it returned (goal, pair-list rebuild, overlap abort,
        step budget) and ``out.overlap`` holds the largest overlap of this call."""
        self.out.overlap = 0.0
        kernel(
            self.pair_forces,
            self.spring_rates,
            self.layer(),
            self.wall,
            self.prm,
            goal,
            STEPS_PER_CALL,
            self.out,
        )

    def start_phase(self, phase: int):
        self.phase = phase
        self.out.strain = 0.0
        self.control.new_phase()

    def compress(self):
        """Preparation: grow the inserted disks to full size between fixed walls (no shear,
        no friction, fixed stiffness), each size increment relaxed for ``GROW_RELAX`` contact
        times; the pre-shear that follows frees the top wall under ``P_ext``."""
        lay = self.layout
        r_full = self.radii[: lay.n_mobile] / self.shrink
        kappa, mu = self.prm.kappa, self.prm.mu
        self.prm.kappa = 1e300  # the wall stays put while the disks grow,
        self.prm.mu = 0.0  # frictionless (no frictional jamming below phi_target)
        control = self.control
        auto, control.auto = control.auto, False
        J = self.scene.protocol.J_initial
        dmax = min(0.02, COMPRESS_DMAX_FACTOR * self.part.displacement_limit)
        abort, self.prm.abort = self.prm.abort, np.inf
        s = self.shrink
        t = 0.0
        while True:
            s = min(1.0, s * (1.0 + GROW_STEP))
            self.grown = s  # (the progress hooks': the size reached)
            self.radii[: lay.n_mobile] = r_full * s
            relax = GROW_RELAX * (GROW_FINAL_RELAX if s == 1.0 else 1.0)
            t += relax * self.prm.dt_c / self.opts.contact_fraction(False)
            self.advance_to(t, J, shear=0.0, dmax=dmax, pressure=0.0)
            if s == 1.0:
                break
        self.radii[: lay.n_mobile] = r_full
        # the drag of the full-size disks (it was set for the shrunk ones at the insertion)
        if self.drag.needs_local_phi:
            self.rebuild()  # local area fractions of the grown layer
        else:
            self.c_t, self.c_r = self._drag_coefficients(None)
        self.prm.kappa, self.prm.mu = kappa, mu
        self.prm.abort = abort
        control.auto = auto
        self.start_phase(PHASE_PRESHEAR)
        control.contact_time()  # the lubricated kernel's bound from here on (if lubricated)

    # ------------------------------------------------------------------ measurements

    def contact_forces(self):
        """``(force, fpair)`` at the current state (springs untouched)."""
        force, _, fpair = measure.layer_contact_forces(self)
        return force, fpair

    def lubrication_forces(self, J_ext: float) -> np.ndarray:
        """Lubrication pair forces at the current state (force on ``j``, ``(m, 2)``).

        The velocities are those of the lubricated solve at this configuration, exactly the
        first Heun stage of the next step (:func:`measure.lubricated_measurement`):
        ``-R_lub (U - U_inf) + R_FE : E_inf``. Disk ``i`` then balances contact + lubrication
        + Stokes drag to solver precision; its velocities are kept in
        ``self.last_lubricated_solve = (U' (N, 3), v_y)`` and the pairs' hydrodynamic
        stresslets on their two spheres in ``self.last_lubricated_stresslets`` ``(m, 6)``. A
        record and a profile at the same state share one solve.
        """
        key = (self.strain, float(J_ext), self.k_n)
        cached = getattr(self, "_lub_cache", None)
        if cached is not None and cached[0] == key and np.array_equal(cached[1], self.pos):
            self.last_lubricated_solve, self.last_lubricated_stresslets = cached[3], cached[4]
            return cached[2]
        fl, solved, st = measure.lubricated_measurement(self, J_ext)
        self.last_lubricated_solve = solved
        self.last_lubricated_stresslets = st
        self._lub_cache = (key, self.pos.copy(), fl, solved, st)
        return fl

    def measure(self, J_ext: float) -> dict[str, float]:
        """Series values at the current state (``P_ext = 1/J_ext``).

        ``P_p`` (and ``tau_virial``): contact stresslets plus, with lubrication, the
        hydrodynamic stresslets ``-R_SU (U - U_inf) + R_SE : E_inf`` of both spheres of every
        lubricated pair (:func:`measure.stresslet_sums`); the method of planes (``P_p`` at the
        bottom and top) sums contact plus lubrication forces across the line.

        ``tau_mean_over_Pext`` is the shear stress on the top wall (the paper's "depth-averaged
        shear stress at the top wall"): the overdamped, x-invariant momentum balance of
        particles plus fluid makes the total shear stress uniform across the layer, so the
        stress on the wall is its depth average, the stresslet virial ``tau_virial`` (the depth
        average of the particle stress, :mod:`granflow.particles.wall_stress`) plus the
        fluid's ``eta_f gammadot`` (the depth average of a Newtonian fluid stress between walls
        moving at ``gammadot H`` apart, whatever its profile; ``J_ext`` in units of ``P_ext``,
        the ``+ J`` term of the steady ``mu(J)``). ``tau_top_pairs`` is the pair (contact and
        lubrication) forces of the mobile disks on the top-wall disks alone: it misses what the
        fluid passes on to the layers next to the walls, where the disks slip, and so falls
        short of the total (``benchmarks/particles_mu_of_J.py``; CHANGELOG.md).

        Approximation: the virial keeps the contact part unsymmetrised (``r_y F_x``) and the
        couple the rotational drag passes to the fluid out; against the stress that balances
        the dissipated power it is low by a share that grows with ``J`` and stays below the
        statistical error of mu (the drag-only comparison: CHANGELOG.md).
        """
        lay = self.layout
        P_ext = 1.0 / J_ext
        _, fpair = self.contact_forces()
        H = self.H
        syy, syx = measure.virial_sums(self.pos, self.pairs, fpair, lay.width)
        ftot = fpair
        if self.part.lubrication:
            f_lub = self.lubrication_forces(J_ext)
            lyy, lxy = measure.stresslet_sums(self.last_lubricated_stresslets)
            syy -= lyy  # P_p = syy / area gains -S_yy / area
            syx -= lxy  # tau = -syx / area gains S_xy / area
            ftot = fpair + f_lub
        area = lay.width * H
        ymob = self.pos[: lay.n_mobile, 1]
        lines = np.array([0.5 * ymob.min(), 0.5 * (H + ymob.max())])
        p_bot, p_top = measure.method_of_planes(self.pos, self.pairs, ftot, lay.width, lines)
        f_top, f_bot = wall_stress.wall_shear_forces(self.pairs, ftot, lay.n_mobile, lay.top_start)
        rec = {
            "strain": self.strain,
            "J_ext": J_ext,
            "H_over_a": H,
            "phi_mean": measure.area_fraction(self.radii, lay.n_mobile, lay.width, H),
            "Pp_bottom_over_Pext": p_bot / P_ext,
            "Pp_mean_over_Pext": syy / area / P_ext,
            "tau_mean_over_Pext": -syx / area / P_ext + J_ext,  # + eta_f gammadot / P_ext
            "max_overlap": float(self.control.tune.record_max),
            "dt": float(self.out.dt),
            "stiffness": self.k_n,
            "Pp_top_over_Pext": p_top / P_ext,
            "wall_velocity": float(self.wall.v_y),
            "tau_virial_over_Pext": -syx / area / P_ext,
            "tau_top_pairs_over_Pext": -f_top / lay.width / P_ext,
            "tau_bottom_over_Pext": f_bot / lay.width / P_ext,
        }
        self.control.tune.record_max = 0.0
        return rec

    def profiles(self, J_ext: float):
        """``(y_over_a, phi, Pp_over_Pext, Pp_planes_over_Pext)`` in slabs of about 3 a.

        ``Pp``: contact stresslets plus, with lubrication, each sphere's hydrodynamic stresslet
        (binned by disk centre, :func:`measure.slab_stresslets`); ``Pp_planes``: the slab
        average of the method of planes of the contact plus lubrication forces.
        """
        lay = self.layout
        _, fpair = self.contact_forces()
        edges = measure.slab_edges(self.H, max_slabs=profile_length(self.scene))
        phi = measure.slab_area_fraction(self.pos, self.radii, lay.width, edges)
        sl, mp = measure.slab_stress(self.pos, self.radii, self.pairs, fpair, lay.width, edges)
        if self.part.lubrication:
            f_lub = self.lubrication_forces(J_ext)
            sl_l = measure.slab_stresslets(
                self.pos, self.pairs, self.last_lubricated_stresslets, lay.width, edges
            )
            _, mp_l = measure.slab_stress(self.pos, self.radii, self.pairs, f_lub, lay.width, edges)
            sl = sl + sl_l
            mp = mp + mp_l
        y = 0.5 * (edges[1:] + edges[:-1])
        return y, phi, sl * J_ext, mp * J_ext

    def check_inside(self):
        """Raise :class:`SolverError` if a mobile disk left the layer."""
        y = self.pos[: self.layout.n_mobile, 1]
        if not (np.all(y > 0.0) and np.all(y < self.H)):
            raise SolverError(f"a particle escaped the walls at strain {self.strain:.6g}")


# ---------------------------------------------------------------------- the solver


def _events(scene):
    """Run-phase events: (strain, record, profile, snapshot), sorted: the kernel lands exactly
    on each.

    Checkpoints are not events (they are taken between kernel calls, where the run would go on
    unchanged, :class:`_Checkpoints`), so the checkpoint interval changes nothing in the
    trajectory. Snapshots (:func:`_snapshot_strains`) are taken at the profile strains and
    the end, events anyway, and at ``engine.snapshot_every``, which adds events."""
    p = scene.protocol
    rec = np.asarray(p.record_strains())  # the record grid every engine shares
    sched = list(p.schedule.kinks()) + list(p.schedule.jumps())
    fine = []
    for i, g in enumerate(p.schedule.segments):  # resolve ramps in 100 pieces
        if g.kind == "ramp":
            fine.extend(np.linspace(p.schedule.segments[i - 1].strain, g.strain, 101)[1:-1])
    all_s = np.unique(np.concatenate([rec, sched, fine]))
    snaps = _snapshot_strains(scene, all_s)
    all_s = np.unique(np.concatenate([all_s, snaps]))
    prof = set(np.asarray(p.record_profiles_at, float).tolist())
    recs = set(rec.tolist())
    snap = set(snaps.tolist())
    return [(float(s), s in recs, s in prof, s in snap) for s in all_s if s <= p.strain]


def _snapshot_strains(scene, events) -> np.ndarray:
    """Strains of the particle snapshots: the profile strains, the end (``protocol.strain``)
    and every ``engine.snapshot_every`` from the step; one within 1e-9 (relative) of an event
    strain is that strain."""
    p = scene.protocol
    end = float(p.strain)
    out = {end, *(float(s) for s in p.record_profiles_at if s <= end)}
    every = scene.engine.options.snapshot_every
    if every != "none":
        ev = np.asarray(events, float)
        for k in range(math.floor(end / every * (1 + 1e-12)) + 1):
            s = min(k * float(every), end)
            near = ev[np.abs(ev - s) <= 1e-9 * max(abs(s), 1.0)] if ev.size else ev
            out.add(float(near[0]) if near.size else s)
    return np.array(sorted(out))


def _preshear_marks(scene) -> list[tuple[float, float]]:
    """Pre-shear strains that are kernel goals, with their strain relative to the step: the
    kept states (``particles.keep_states_every``, counted back from the step: ``-k every``
    exactly) and the end ``(total, 0)``."""
    total = float(scene.particles.preshear_strain)
    every = float(scene.particles.keep_states_every)
    marks = [(total, 0.0)]
    if every > 0 and total > 0:
        k = 1
        while total - k * every > 1e-9 * max(total, 1.0):
            marks.append((total - k * every, -k * every))
            k += 1
    return sorted(marks)


class _Checkpoints:
    """When to checkpoint: at the first kernel return past every ``engine.checkpoint_every``
    strain of a phase and after ``engine.checkpoint_wall`` of wall time, and at the phase
    boundaries (the end of the preparation, the end of the pre-shear); never a kernel goal,
    so a checkpoint changes nothing in the trajectory."""

    def __init__(self, scene, hooks):
        import time

        self._clock = time.monotonic
        opts = scene.engine.options
        self.every = float(opts.checkpoint_every)
        self.wall = float(opts.checkpoint_wall_seconds)
        self.hooks = hooks
        self.last_wall = self._clock()
        self.next_strain = None
        self.progress = None  # called first at every kernel return (:class:`_Progress`)

    def phase_started(self, sim) -> None:
        self.next_strain = sim.strain + self.every

    def now(self, sim) -> None:
        self.hooks.checkpoint(sim.checkpoint_state())
        self.last_wall = self._clock()
        self.next_strain = sim.strain + self.every

    def __call__(self, sim) -> None:  # Simulation.on_return
        self.hooks.tick()  # the store flushes buffered records by wall time
        if self.progress is not None:
            self.progress(sim)
        if sim.phase == PHASE_COMPRESS:
            return  # the preparation restarts from scratch on resume
        if self.next_strain is None:
            self.phase_started(sim)
        if sim.strain >= self.next_strain or self._clock() - self.last_wall >= self.wall:
            self.now(sim)


class _Progress:
    """What the progress hooks hear between kernel calls: the phase and how far it is
    (``hooks.progress``), and in the pre-shear its records (``hooks.preshear``, at the first
    kernel return past every ``preshear_strain / PRESHEAR_RECORDS``, ``strain`` relative to
    the step). Measuring there changes nothing in the trajectory (the state is read, and the
    largest-overlap counter it resets starts again at the step)."""

    def __init__(self, scene, hooks):
        self.hooks = hooks
        self.total = float(scene.particles.preshear_strain)
        self.every = self.total / PRESHEAR_RECORDS if self.total > 0 else math.inf
        self.J_i = scene.protocol.J_initial
        self.next_record = 0.0
        self.strain = float(scene.protocol.strain)

    def __call__(self, sim) -> None:
        if sim.phase == PHASE_COMPRESS:
            grown, shrink = getattr(sim, "grown", sim.shrink), sim.shrink
            share = math.log(grown / shrink) / math.log(1 / shrink) if shrink < 1 else 1.0
            self.hooks.progress("prepare", share, 1.0)
        elif sim.phase == PHASE_PRESHEAR:
            self.hooks.progress("pre-shear", sim.strain, self.total)
            if sim.strain >= self.next_record:
                self.record(sim)
        else:
            self.hooks.progress("run", sim.strain, self.strain)

    def start(self, sim) -> None:
        """The pre-shear starts at strain 0 (its first record) or resumes at ``sim.strain``
        (from a checkpoint, taken after the record of its interval: the next one)."""
        self.hooks.progress("pre-shear", sim.strain, self.total)
        if sim.strain == 0.0:
            self.record(sim)
        elif math.isfinite(self.every):
            self.next_record = (math.floor(sim.strain / self.every + 1e-9) + 1) * self.every

    def record(self, sim) -> None:
        rec = sim.measure(self.J_i)
        rec["strain"] = float(sim.strain) - self.total
        self.hooks.preshear(rec)
        k = math.floor(sim.strain / self.every + 1e-9) + 1
        self.next_record = k * self.every


def _keep_state(hooks, strain: float, sim) -> None:
    """Hand a restart state to the hooks that keep them (the run store's ``states/``)."""
    hooks.keep_state(float(strain), sim.state_dict())


def run_member(
    scene, hooks=(), member: int = 0, state: dict | None = None, stop=None,
    start: dict | None = None, start_source: str = "",
) -> Simulation:  # fmt: skip
    """Run one member (``particles.seed + member``) to the end, or continue from ``state``
    (a checkpoint dict, see :meth:`Simulation.state_dict`), or branch from ``start`` (a kept
    state of another run, :meth:`Simulation.branch`). ``stop``: a :class:`threading.Event`;
    once set, the member raises ``KeyboardInterrupt`` at its next kernel call (within a
    pair-list rebuild's worth of steps), keeping what it wrote.

    Kept states (``hooks.keep_state(strain, state)``, strain relative to the step): the end of
    the preparation (``-preshear_strain``), every ``particles.keep_states_every`` strain of the
    pre-shear counted back from the step, and the step itself (0: the end of the pre-shear).

    Snapshots (``hooks.snapshot(strain, data, meta)``, :func:`granflow.particles.snapshots.
    particle_snapshot`): at the profile strains, every ``engine.snapshot_every`` and the end.
    """
    hk = hooks if isinstance(hooks, Hooks) else Hooks(hooks)
    if state is not None:
        sim = Simulation.from_state(scene, state)
    elif start is not None:
        sim = Simulation.branch(scene, start, member, source=start_source)
    else:
        sim = Simulation(scene, member)
    sim.stop = stop
    cps = _Checkpoints(scene, hk)
    sim.on_return = cps
    p = scene.protocol
    hk.start(_run_info(scene))
    J_i = p.J_initial
    total = float(scene.particles.preshear_strain)
    prog = cps.progress = _Progress(scene, hk)
    if sim.phase == PHASE_COMPRESS:
        hk.progress("prepare", 0.0, 1.0)
        sim.compress()
        hk.progress("prepare", 1.0, 1.0)
        _keep_state(hk, -total, sim)
        cps.now(sim)  # a phase boundary
    if sim.phase == PHASE_PRESHEAR:
        cps.phase_started(sim)
        prog.start(sim)
        for s, relative in _preshear_marks(scene):
            if s <= sim.strain:
                continue
            sim.advance_to(s, J_i)
            if relative < 0.0:
                _keep_state(hk, relative, sim)
        sim.check_inside()
        prog.record(sim)  # the end of the pre-shear: strain 0, at J_initial
        _keep_state(hk, 0.0, sim)
        sim.start_phase(PHASE_RUN)
        sim.control.tune.record_max = 0.0
        sim.events_done = 0
        cps.now(sim)  # at the step
    events = _events(scene)
    done = sim.events_done
    if done < 0:  # a checkpoint of an older granflow: events up to its strain are done
        done = sum(1 for e in events if e[0] <= sim.strain)
    cps.phase_started(sim)
    prev = events[done - 1][0] if done > 0 else 0.0
    for k in range(done, len(events)):
        s, is_rec, is_prof, is_snap = events[k]
        J_here = p.schedule(s)
        # J over the interval ending at s: the schedule at its midpoint (steps are events)
        J_int = p.schedule(0.5 * (prev + s)) if s > 0 else p.schedule(0.0)
        if s > sim.strain:
            sim.advance_to(s, J_int)
        if is_rec or is_prof or is_snap:
            sim.check_inside()
        if is_rec:
            rec = sim.measure(J_here)
            rec["strain"] = s
            hk.record(rec)
        if is_prof:
            y, phi, pp, _ = sim.profiles(J_here)
            hk.profile(ProfileRecord(strain=s, y_over_a=y, phi=phi, Pp_over_Pext=pp))
        if is_snap:  # per-particle forces: only here (the physics a scene asks for)
            data, meta = particle_snapshot(sim, J_here)
            meta["strain"] = s
            hk.snapshot(s, data, meta)
        sim.events_done = k + 1
        prev = s
    return sim


class ParticleSolver(Solver):
    """The numba DEM engine of the paper's pressure-imposed sheared layer."""

    name = "particles"
    Options = ParticleOptions
    particle_section = ParticleSection
    sections = ()

    @classmethod
    def check_scene(cls, scene):
        part = scene.particles
        radii = scene.suspension.radii
        width = part.box_width(radii, scene.rheology.phi_c)
        opts = scene.engine.options.resolved(part.lubrication, max(radii))
        reach = 2 * max(radii) + opts.skin
        if width < 3 * reach:
            key = (
                "particles.aspect_ratio"
                if part.aspect_ratio is not None
                else ("particles.width_over_a")
            )
            raise SceneError(
                key,
                f"a box width l_x/a >= {3 * reach:.3g} (three pair-list cells at this size "
                "ratio and skin)",
                round(width, 4),
            )
        from granflow.particles.config import mean_square_radius

        area = part.count * math.pi * mean_square_radius(radii, part.large_area_share)
        H_c = area / (width * scene.rheology.phi_c)
        if H_c < 4.0 * max(radii):
            raise SceneError(
                "particles.count",
                f"enough disks for a layer >= {4 * max(radii):.3g} a thick in a box "
                f"{width:.4g} a wide (here {H_c:.3g} a at phi_c)",
                part.count,
            )
        if part.lubrication:  # the pair list must reach the lubrication cut-off
            from granflow.particles.config import MIN_LUBRICATION_MARGIN, lubrication_skin

            need = lubrication_skin(max(radii), MIN_LUBRICATION_MARGIN)
            if opts.skin < need:
                raise SceneError(
                    "engine.skin",
                    f'"auto" or a skin >= {need:.3g} a with particles.lubrication = true (the '
                    "list must hold every pair within the lubrication cut-off 1.25 (a_i + a_j) "
                    "plus a margin for the motion between rebuilds)",
                    opts.skin,
                )
        frac = opts.contact_time_fraction
        if frac != "auto" and frac > 1.0 and not (part.lubrication and opts.springs == "implicit"):
            raise SceneError(
                "engine.contact_time_fraction",
                "a fraction <= 1 of the contact relaxation time (above 1 only with "
                'particles.lubrication = true and engine.springs = "implicit")',
                frac,
            )
        if scene.protocol.J_initial <= 0:
            raise SceneError(
                "protocol.J_initial",
                "a viscous number > 0 for the particle engine (it pre-shears at J_initial)",
                scene.protocol.J_initial,
            )

    def run(
        self,
        scene,
        hooks: Sequence = (),
        *,
        resume: dict | None = None,
        quick: bool = False,
        member: int | None = None,
    ):
        """Run ``scene`` and call ``hooks`` at its record points.

        Parameters
        ----------
        resume : dict, optional
            A checkpoint (:meth:`Simulation.state_dict`) to continue from bit-for-bit; for a
            run with realisations, ``{"members": {k: checkpoint or None}, "member_status":
            {k: status}}`` as the run store gives it.
        quick : bool
            Shrink the scene to the ``--quick`` size
            (:meth:`ParticleSection.quick_overrides`).
        member : int, optional
            Run only this realisation (seed ``particles.seed + member``) on ``hooks``.
        """
        if quick:
            scene = quick_scene(scene)
        n = scene.particles.realizations
        if member is not None or n == 1:
            state = resume
            if resume is not None and "members" in resume:
                state = resume["members"].get(0)
            k = member or 0
            start, source = (None, "") if state is not None else start_state(scene, k)
            run_member(scene, hooks, member=k, state=state, start=start, start_source=source)
            return
        run_members(scene, hooks, resume)


def start_state(scene, member: int) -> tuple[dict | None, str]:
    """``(state, source)`` member ``member`` branches from (``particles.start_from``), or
    ``(None, "")`` for a new layer. Raises :class:`SceneError` naming the key when the spec
    names no readable kept state."""
    specs = scene.particles.start_specs()
    if not specs:
        return None, ""
    from granflow import states

    spec = specs[member]
    single = isinstance(scene.particles.start_from, str)
    try:
        path, _ = states.parse_spec(spec)
        pick = member if (single and states.member_count(path) > 0) else None
        if single and pick is None and scene.particles.realizations > 1:
            raise states.StateError(
                f"{str(path)!r} is a single run: {scene.particles.realizations} realisations "
                "need a list of state specs (one per realisation, e.g. states of one long "
                "pre-shear kept with particles.keep_states_every) or a source with as many "
                "realisations"
            )
        state, info = states.read_state(spec, member=pick)
    except states.StateError as exc:
        raise SceneError("particles.start_from", "a readable kept state", spec, str(exc)) from None
    return state, info["source"]


def quick_scene(scene):
    """The ``--quick`` size of a particle scene (a short check of a scene, not a result).

    :meth:`ParticleSection.quick_overrides` (N = 150 in a box 20 a wide, pre-shear 2, strain
    2), with the strain after the step shortened by ``sqrt(J_min / 1.6e-3)`` when the
    smallest imposed ``J_min`` is below the dilation scene's (the cost per strain grows as
    ``1/J``): 0.5 for the compaction scene. Profile strains beyond the end are dropped and the
    end strain is added.
    """
    over = dict(ParticleSection.quick_overrides())
    p = scene.protocol
    J_min = min([p.J_initial] + [g.J for g in p.schedule.segments])
    end = min(p.strain, over["protocol.strain"] * min(1.0, math.sqrt(J_min / 1.6e-3)))
    over["protocol.strain"] = end
    over["protocol.first_record"] = min(p.first_record, end)
    rpa = [s for s in scene.protocol.record_profiles_at if s < end] + [end]
    over["protocol.record_profiles_at"] = sorted(set(rpa))
    return scene.with_overrides(over)


def _member_job(scene, member_hooks_list, k, state, stop=None):
    hk = Hooks(member_hooks_list)
    try:
        start, source = (None, "") if state is not None else start_state(scene, k)
        run_member(scene, hk, member=k, state=state, stop=stop, start=start, start_source=source)
    except KeyboardInterrupt:
        hk.finish("interrupted", "interrupted")
        raise
    except Exception as exc:
        hk.finish("failed", str(exc))
        raise
    hk.finish("complete")
    return k


def run_members(scene, hooks=(), resume: dict | None = None):
    """Realisations ``0 .. n-1`` with seeds ``particles.seed + k``, each on its own member
    hooks (:func:`granflow.hooks.member_hooks`; the run store averages them), through the
    ensemble path (:func:`granflow.executors.run_members_threads`): in up to
    ``engine.workers`` threads (the time-step kernel runs without the GIL). A failed member
    does not stop the others (its error is raised once they have ended); Ctrl-C stops every
    running member at its next kernel call. With ``resume``, members marked complete are
    skipped and the others continue from their checkpoints."""
    from granflow.executors import run_members_threads
    from granflow.hooks import member_hooks

    hk = hooks if isinstance(hooks, Hooks) else Hooks(hooks)
    hk.start(_run_info(scene))
    jobs = {}
    for k in range(scene.particles.realizations):
        state = None
        if resume is not None:
            if resume.get("member_status", {}).get(k) == "complete":
                continue
            state = resume.get("members", {}).get(k)
        jobs[k] = (member_hooks(hk, k), state)

    def run_one(k, stop):
        mh, state = jobs[k]
        _member_job(scene, mh, k, state, stop)

    run_members_threads(run_one, list(jobs), scene.engine.options.workers)


def profile_length(scene) -> int:
    """Profile points of a run: the slabs of a layer at area fraction 0.2, plus margin
    (a taller layer gets wider slabs, :func:`granflow.particles.measure.slab_edges`)."""
    from granflow.particles.config import mean_square_radius

    part = scene.particles
    radii = scene.suspension.radii
    width = part.box_width(radii, scene.rheology.phi_c)
    area = part.count * math.pi * mean_square_radius(radii, part.large_area_share)
    return round(area / (width * 0.2) / 3.0) + 4


def _run_info(scene, length: int | None = None) -> RunInfo:
    p = scene.protocol
    if length is None:
        length = profile_length(scene)
    return RunInfo(
        solver="particles",
        scene=scene.to_dict(),
        profile_length=length,
        extra_series=EXTRA_SERIES,
        profile_strains=tuple(p.record_profiles_at),
        extra_units=dict(EXTRA_UNITS),
        # the preparation is short (not predicted); the pre-shear and the run are weighted
        # alike per strain (both are sheared layers of the same disks)
        phases=(
            ("prepare", 1.0, 0.0),
            ("pre-shear", float(scene.particles.preshear_strain), 1.0),
            ("run", float(p.strain), 1.0),
        ),
        progress_by="records+strain",
    )


__all__ = ["SERIES", "ParticleSolver", "Simulation", "run_member"]
