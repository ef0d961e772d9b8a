"""The progress bar of a run: :class:`ProgressHook` (one tqdm bar over the run's phases) and
:class:`ProgressClock` (its fraction done and wall-time ETA)."""

from __future__ import annotations

import numpy as np

from granflow.hooks import Hook

#: the share of the run's work measured before :class:`ProgressClock` gives an ETA
MIN_MEASURED = 0.01


class ProgressClock:
    """How far a run of named phases is, and when it will end (the logic of
    :class:`ProgressHook`, fed wall times so that it can be tested).

    The run is its phases (:attr:`~granflow.hooks.RunInfo.phases`: ``(name, amount, weight)``), the
    last one the records' (strain since the step). Its *work* is ``sum(amount * weight)``; a phase's
    progress is ``done / amount``, the records' phase's that of
    :attr:`~granflow.hooks.RunInfo.progress_by` (the share of the record strains passed, or its mean
    with the share of strain). The rate (wall seconds per unit of work) is measured from the first
    progress report on, so the set-up before it (compiling kernels, building the layer) does not
    count; the ETA is the work left at that rate. No ETA until there is work done to measure (a
    phase of weight 0 such as the particle preparation is not predicted).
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
