"""The hook contract: what a solver calls at its record points.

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
