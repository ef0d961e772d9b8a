"""Hooks: what a solver calls at its record points.

A solver knows nothing of files or progress bars. It calls, in order,

- ``start(info)`` once, with a :class:`RunInfo`;
- ``record(rec)`` at every series record (a dict of the ``series/`` names to floats);
- ``profile(prof)`` at every requested profile strain (a :class:`ProfileRecord`);
- ``checkpoint(state)`` where the engine supports resuming (a dict of numpy arrays);
- ``snapshot(strain, data, meta)`` where a particle engine takes a snapshot of its particles
  (``data``: the arrays of :data:`SNAPSHOT_FIELDS` it has, ``meta``: plain scalars);
- ``progress(phase, done, total)`` where an engine is in a phase of :attr:`RunInfo.phases`
  before its records come (the particle engine's preparation and pre-shear);
- ``preshear(rec)`` at every record of a pre-shear (before the step: ``strain`` relative to
  the step, negative; the run store's ``preshear/``);

and the runner (:func:`granflow.run`) calls ``finish(status, message)`` once, also when the
solver raised or was interrupted. Hooks must not raise on ``finish``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import attrs
import numpy as np

#: the series every solver writes (DESIGN.md, schema granflow-run/1)
SERIES = (
    "strain",
    "J_ext",
    "H_over_a",
    "phi_mean",
    "Pp_bottom_over_Pext",
    "Pp_mean_over_Pext",
    "tau_mean_over_Pext",
)

#: units attribute of each series (dimensionless ones say so)
SERIES_UNITS = {name: "dimensionless" for name in SERIES}


#: per-particle arrays of a particle snapshot: name -> (dimension names, units). Engine
#: units (length ``a``, time ``1/gammadot``, force per unit depth of the monolayer
#: ``eta_f gammadot a``). Walls included: mobile disks first, then the bottom-wall and the
#: top-wall disks (``species``). ``lubrication_force`` only when the scene is lubricated.
SNAPSHOT_FIELDS = {
    "position": (("particle", "xy"), "mean_radius"),
    "radius": (("particle",), "mean_radius"),
    "species": (("particle",), "dimensionless"),  # SPECIES codes
    "velocity": (("particle", "xy"), "mean_radius*shear_rate"),
    "angular_velocity": (("particle",), "shear_rate"),
    "contact_force": (("particle", "xy"), "fluid_viscosity*shear_rate*mean_radius"),
    "lubrication_force": (("particle", "xy"), "fluid_viscosity*shear_rate*mean_radius"),
    "pressure_over_Pext": (("particle",), "dimensionless"),
}

#: values of a snapshot's ``species`` array
SPECIES = {0: "small", 1: "large", 2: "bottom_wall", 3: "top_wall"}


@attrs.frozen
class RunInfo:
    """What a solver tells its hooks at the start of a run.

    Attributes
    ----------
    solver : str
        Registered name of the solver.
    scene : dict
        The resolved scene (plain TOML/JSON values, quantities as strings).
    profile_length : int
        Number of points of each profile row (longer rows are an error; shorter ones are
        NaN-padded).
    extra_series : tuple of str
        Engine-specific series written beside :data:`SERIES` (e.g. ``"dt"``).
    profile_strains : tuple of float
        The strains at which profiles will be recorded.
    """

    solver: str
    scene: dict
    profile_length: int
    extra_series: tuple[str, ...] = ()
    profile_strains: tuple[float, ...] = ()
    extra_units: dict = attrs.field(factory=dict)
    #: the phases of the run, in order, as ``(name, amount, weight)``: ``progress`` calls
    #: name them (``done`` of ``amount``), the last one is the records' (strain since the step
    #: up to ``protocol.strain``); ``weight`` is the expected wall time per unit of ``amount``
    #: relative to the others (0: not predicted, e.g. a short preparation). Empty: one phase,
    #: the records'.
    phases: tuple = ()
    #: what measures the progress of the records' phase: ``"records"`` (the share of the
    #: scene's record strains passed: an adaptive solver that resolves each log-spaced
    #: record alike) or ``"records+strain"`` (the mean of that and the share of strain)
    progress_by: str = "records"


@attrs.frozen
class ProfileRecord:
    """Profiles at one strain: cell centres ``y/a``, ``phi`` and ``P_p/P_ext``."""

    strain: float
    y_over_a: np.ndarray
    phi: np.ndarray
    Pp_over_Pext: np.ndarray


class Hook:
    """Base hook: every method does nothing; override what you need."""

    def start(self, info: RunInfo) -> None:
        pass

    def record(self, rec: dict[str, float]) -> None:
        pass

    def profile(self, prof: ProfileRecord) -> None:
        pass

    def checkpoint(self, state: dict[str, Any]) -> None:
        pass

    def keep_state(self, strain: float, state: dict[str, Any]) -> None:
        """A restart state to keep for good (strain relative to the step; the run store's
        ``states/``, :mod:`granflow.states`): what ``particles.start_from`` branches from."""

    def snapshot(self, strain: float, data: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        """The particles at ``strain`` (since the step): ``data`` the per-particle arrays of
        :data:`SNAPSHOT_FIELDS`, ``meta`` plain scalars (``J_ext``, ``H_over_a``,
        ``width_over_a``, ...); the run store's ``snapshots/``."""

    def tick(self) -> None:
        """Called by the engines between two calls of their compiled step loops (every ~0.1 s
        of a running solve, records or not): a chance to flush by wall time."""

    def progress(self, phase: str, done: float, total: float) -> None:
        """The solver is in ``phase`` (a name of :attr:`RunInfo.phases`), ``done`` of
        ``total`` (strain, or a share of its work)."""

    def preshear(self, rec: dict[str, float]) -> None:
        """A record of the pre-shear (the names of ``record``; ``strain`` relative to the
        step, <= 0)."""

    def finish(self, status: str, message: str = "") -> None:
        pass


class Hooks(Hook):
    """Several hooks called in order, as one."""

    def __init__(self, hooks: Iterable[Hook] = ()):
        self.hooks = list(hooks)

    def start(self, info):
        for h in self.hooks:
            h.start(info)

    def record(self, rec):
        for h in self.hooks:
            h.record(rec)

    def profile(self, prof):
        for h in self.hooks:
            h.profile(prof)

    def checkpoint(self, state):
        for h in self.hooks:
            h.checkpoint(state)

    def keep_state(self, strain, state):
        for h in self.hooks:
            keep = getattr(h, "keep_state", None)  # (a hook written before keep_state)
            if keep is not None:
                keep(strain, state)

    def snapshot(self, strain, data, meta):
        for h in self.hooks:
            snap = getattr(h, "snapshot", None)  # (a hook written before snapshot)
            if snap is not None:
                snap(strain, data, meta)

    def tick(self):
        for h in self.hooks:
            tick = getattr(h, "tick", None)  # (a hook written before tick)
            if tick is not None:
                tick()

    def progress(self, phase, done, total):
        for h in self.hooks:
            fn = getattr(h, "progress", None)  # (a hook written before progress)
            if fn is not None:
                fn(phase, done, total)

    def preshear(self, rec):
        for h in self.hooks:
            fn = getattr(h, "preshear", None)
            if fn is not None:
                fn(rec)

    def finish(self, status, message=""):
        for h in self.hooks:
            try:
                h.finish(status, message)
            except Exception:  # a failing hook must not hide the run's own outcome
                pass


class MemoryHook(Hook):
    """Keeps everything in memory: ``series`` (dict of arrays), ``profiles`` (list) and
    ``snapshots`` (strain -> ``(data, meta)``)."""

    def __init__(self):
        self.info: RunInfo | None = None
        self._rows: list[dict[str, float]] = []
        self.profiles: list[ProfileRecord] = []
        self.snapshots: dict[float, tuple[dict[str, np.ndarray], dict[str, Any]]] = {}
        self.checkpoints: list[dict[str, Any]] = []
        self.preshear_rows: list[dict[str, float]] = []
        self.phases: list[tuple[str, float, float]] = []
        self.status: str | None = None
        self.message = ""

    def progress(self, phase, done, total):
        self.phases.append((str(phase), float(done), float(total)))

    def preshear(self, rec):
        self.preshear_rows.append(dict(rec))

    def start(self, info):
        self.info = info

    def record(self, rec):
        self._rows.append(dict(rec))

    def profile(self, prof):
        self.profiles.append(prof)

    def checkpoint(self, state):
        self.checkpoints.append(state)

    def snapshot(self, strain, data, meta):
        self.snapshots[float(strain)] = (dict(data), dict(meta))

    def finish(self, status, message=""):
        self.status, self.message = status, message

    @property
    def series(self) -> dict[str, np.ndarray]:
        if not self._rows:
            return {}
        keys = self._rows[0].keys()
        return {k: np.array([r.get(k, np.nan) for r in self._rows]) for k in keys}


#: the share of the run's work measured before :class:`ProgressClock` gives an ETA
MIN_MEASURED = 0.01


class ProgressClock:
    """How far a run of named phases is, and when it will end (the logic of
    :class:`ProgressHook`, fed wall times so that it can be tested).

    The run is its phases (:attr:`RunInfo.phases`: ``(name, amount, weight)``), the last one
    the records' (strain since the step). Its *work* is ``sum(amount * weight)``; a phase's
    progress is ``done / amount``, the records' phase's that of :attr:`RunInfo.progress_by`
    (the share of the record strains passed, or its mean with the share of strain). The rate
    (wall seconds per unit of work) is measured from the first progress report on, so the
    set-up before it (compiling kernels, building the layer) does not count; the ETA is the
    work left at that rate. No ETA until there is work done to measure (a phase of weight 0
    such as the particle preparation is not predicted).
    """

    def __init__(self, phases=(), total_strain: float = 0.0, record_strains=(), by="records"):
        self.total_strain = float(total_strain)
        self.phases = [(str(n), float(a), float(w)) for n, a, w in phases] or [
            ("run", self.total_strain, 1.0)
        ]
        self.by = by
        self.records = np.asarray(sorted(record_strains), dtype=float)
        self.index = 0  # the current phase
        self.done = 0.0  # its amount done
        self.n_records = 0
        self.strain = 0.0
        self._t0: float | None = None  # the first report with work done
        self._w0 = 0.0

    @property
    def phase(self) -> str:
        return self.phases[self.index][0]

    def _work_of(self, k: int) -> float:
        _, amount, weight = self.phases[k]
        return max(amount, 0.0) * weight

    @property
    def total_work(self) -> float:
        return sum(self._work_of(k) for k in range(len(self.phases)))

    def _share(self) -> float:
        """The current phase's share done, 0..1."""
        amount = self.phases[self.index][1]
        if self.index == len(self.phases) - 1:  # the records' phase
            by_strain = self.strain / self.total_strain if self.total_strain > 0 else 0.0
            if self.records.size:
                passed = np.searchsorted(self.records, self.strain * (1 + 1e-12), side="right")
                by_rec = max(passed, self.n_records) / self.records.size
            else:
                by_rec = by_strain
            share = by_rec if self.by == "records" else 0.5 * (by_rec + by_strain)
        else:
            share = self.done / amount if amount > 0 else 0.0
        return min(max(share, 0.0), 1.0)

    @property
    def work_done(self) -> float:
        done = sum(self._work_of(k) for k in range(self.index))
        return done + self._share() * self._work_of(self.index)

    @property
    def fraction(self) -> float:
        """The share of the run done, 0..1 (in work)."""
        total = self.total_work
        return min(self.work_done / total, 1.0) if total > 0 else 0.0

    def _mark(self, now: float) -> None:
        if self._t0 is None and self._work_of(self.index) > 0:
            self._t0, self._w0 = now, self.work_done

    def report(self, phase: str, done: float, now: float) -> None:
        """The solver is in ``phase``, ``done`` of its amount (strain in the records' phase)."""
        names = [n for n, _, _ in self.phases]
        if phase in names:
            k = names.index(phase)
            if k > self.index:
                self.index, self.done = k, 0.0
            if k == self.index:
                if k == len(self.phases) - 1:
                    self.strain = max(self.strain, float(done))
                else:
                    self.done = max(self.done, float(done))
        self._mark(now)

    def record(self, strain: float, now: float) -> None:
        """A record at ``strain`` (the records' phase)."""
        last = len(self.phases) - 1
        if self.index < last:
            self.index, self.done = last, 0.0
        self.n_records += 1
        self.strain = max(self.strain, float(strain))
        self._mark(now)

    def eta(self, now: float) -> float | None:
        """Wall seconds left (None: not known yet)."""
        if self._t0 is None:
            return None
        gained = self.work_done - self._w0
        if gained < MIN_MEASURED * self.total_work or gained <= 0 or now <= self._t0:
            return None  # (too little measured yet)
        rate = (now - self._t0) / gained
        return max(self.total_work - self.work_done, 0.0) * rate

    def describe(self) -> str:
        """``"<phase> <done>/<amount>"`` (strain), or the records' strain."""
        name, amount, _ = self.phases[self.index]
        if self.index == len(self.phases) - 1:
            return f"{name} strain {self.strain:.3g}/{self.total_strain:.3g}"
        if name == "prepare":
            return f"{name} {100.0 * self._share():.0f}%"
        return f"{name} strain {self.done:.3g}/{amount:.3g}"


def _clock_text(seconds: float | None) -> str:
    if seconds is None or not np.isfinite(seconds):
        return "?"
    s = round(float(seconds))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class ProgressHook(Hook):
    """One tqdm bar over the whole run, its phases named (the particle engine's
    ``prepare``, ``pre-shear``, then ``run``), with a wall-time ETA
    (:class:`ProgressClock`); shown only for runs longer than ``delay`` seconds."""

    def __init__(self, total_strain: float, delay: float = 2.0, desc: str = "granflow"):
        self.total = float(total_strain)
        self.delay = delay
        self.desc = desc
        self._bar = None
        self._last = 0.0
        self.clock: ProgressClock | None = None
        self._clock_fn = None
        self._started = 0.0
        self._shown = -1.0

    def start(self, info):
        import time

        from tqdm.auto import tqdm

        # the scene the solver runs (a --quick run is shorter than the scene it was given)
        scene = info.scene if isinstance(info.scene, dict) else {}
        prot = scene.get("protocol", {}) if isinstance(scene.get("protocol"), dict) else {}
        try:
            self.total = float(prot["strain"])
        except (KeyError, TypeError, ValueError):
            pass
        records = _record_strains(scene)
        phases = tuple(getattr(info, "phases", ()) or ())
        by = getattr(info, "progress_by", "records")
        self.clock = ProgressClock(phases, self.total, records, by)
        self._clock_fn = time.perf_counter
        self._started = self._clock_fn()
        self._bar = tqdm(
            total=1000,
            delay=self.delay,
            desc=self.desc,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {unit}",  # (unit: our text)
            unit="",
            leave=False,
        )
        self._update(force=True)

    def _update(self, force: bool = False) -> None:
        if self._bar is None or self.clock is None:
            return
        now = self._clock_fn()
        if not force and now - self._shown < 0.2:
            return
        self._shown = now
        c = self.clock
        self._bar.n = round(1000 * c.fraction)
        elapsed = now - self._started
        self._bar.unit = (
            f"{c.describe()} [{_clock_text(elapsed)} elapsed, ETA {_clock_text(c.eta(now))}]"
        )
        if elapsed >= self.delay:  # (tqdm's own delay applies to its update() only)
            self._bar.refresh()

    def progress(self, phase, done, total):
        if self.clock is not None:
            self.clock.report(phase, done, self._clock_fn())
            self._update()

    def record(self, rec):
        if self.clock is not None:
            s = max(0.0, float(rec.get("strain", 0.0)))
            self._last = s
            self.clock.record(s, self._clock_fn())
            self._update()

    def finish(self, status, message=""):
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _record_strains(scene: dict) -> tuple[float, ...]:
    """The record strains of a resolved scene (the grid every engine records on), or ()."""
    try:
        from granflow.scene import load_scene

        return tuple(load_scene(scene).protocol.record_strains())
    except Exception:
        return ()


def member_hooks(hooks, k: int) -> list[Hook]:
    """The hooks that record realisation ``k`` of a run with several independent members.

    Every hook (looked for inside :class:`Hooks` too) that has a ``for_member(k)`` method —
    the run-store writer, :class:`granflow.runs.store.StoreWriter` — gives its member hook;
    the others (progress bar, memory) are left out. The member hooks are picklable before
    ``start``, so a member can run in another process. A solver calls ``start``, ``record``,
    ``profile`` and ``finish`` on each member's hooks itself; the root store's ``series/`` then
    holds the mean over the members (and ``series_stderr/`` its standard error) when the run
    finishes.
    """
    found: list[Hook] = []

    def walk(h):
        if isinstance(h, Hooks):
            for sub in h.hooks:
                walk(sub)
        elif hasattr(h, "for_member"):
            found.append(h.for_member(k))
        elif isinstance(h, (list, tuple)):
            for sub in h:
                walk(sub)

    walk(hooks)
    return found
