"""Small fake solvers for the run store, runner and CLI tests.

They emit records through the hooks as a real engine does, with a simple exponential
relaxation from the initial to the final steady state (H, phi) on a strain scale ``gamma0``,
so the stored numbers are physically shaped but cheap. Used in-process (``register`` patches
the registry) and as a script for the subprocess tests::

    python fake_solvers.py run SCENE_OVERRIDES... OUT.zarr      # the runner, fake-slow solver
    python fake_solvers.py cli [--at T] ARGV...                 # granflow.cli.main(ARGV)
    python fake_solvers.py write OUT.zarr                       # flushes without a pause

``--at T`` waits until the wall time ``T`` (seconds since the epoch) before it starts, so two
processes can be made to start at the same instant. ``write`` writes the records of
:class:`EndlessSolver` (strain ``k * 0.01``) with a :class:`StoreWriter` that flushes at every
record, and a profile every 10 records, without pause, until it is killed (for kills landing
in the middle of a flush).

As a script it always takes Ctrl-C (SIGINT) as KeyboardInterrupt, like a command run in a
terminal: a process started in the background of a non-interactive shell (``pytest ... &``,
some CI runners) inherits SIGINT *ignored*, and Python then keeps ignoring it.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from granflow import registry
from granflow.continuum.options import ContinuumOptions
from granflow.errors import SolverError
from granflow.hooks import Hooks, ProfileRecord, RunInfo
from granflow.solvers import Solver


def record_strains(scene) -> list[float]:
    """Strain 0, then log-spaced records from ``first_record`` to ``strain``, plus the
    profile strains."""
    p = scene.protocol
    decades = math.log10(p.strain / p.first_record)
    n = max(2, round(decades * 8) + 1)
    s = set(np.geomspace(p.first_record, p.strain, n).tolist())
    s |= set(p.record_profiles_at) | {0.0}
    return sorted(s)


class FakeSolver(Solver):
    """Relaxes H and phi exponentially to the final steady state; no real physics."""

    name = "fake"
    Options = ContinuumOptions
    sections = ("layer",)
    cells = 8
    sleep = 0.0  # wall seconds per record
    stop_after: int | None = None  # raise after this many records
    stop_with: type[BaseException] = KeyboardInterrupt
    checkpoint_every: int | None = None

    def info(self, scene) -> RunInfo:
        return RunInfo(
            solver=self.name,
            scene=scene.to_dict(),
            profile_length=self.cells,
            extra_series=("dt",),
            profile_strains=tuple(scene.protocol.record_profiles_at),
            extra_units={"dt": "dimensionless"},
        )

    def state(self, scene, s: float) -> dict[str, float]:
        J_i, J_f = scene.protocol.J_initial, scene.protocol.J_final
        phi_i = scene.phi_initial
        phi_f = float(scene.rheology.phi_ss(J_f))
        H_i = scene.layer.height_over_a
        g0 = getattr(scene.closure, "gamma0", 0.5)
        w = math.exp(-s / max(g0, 1e-3))
        phi = phi_f + (phi_i - phi_f) * w
        ratio = J_f / J_i if J_i > 0 else 10.0
        Pp = 1.0 + (ratio - 1.0) * w
        return {
            "strain": s,
            "J_ext": scene.protocol.schedule(s),
            "H_over_a": phi_i * H_i / phi,
            "phi_mean": phi,
            "Pp_bottom_over_Pext": 1.0 + (ratio - 1.0) * w * 0.5,
            "Pp_mean_over_Pext": Pp,
            "tau_mean_over_Pext": 0.3 * Pp,
            "dt": s * 0.1,
        }

    def profile(self, scene, s: float) -> ProfileRecord:
        rec = self.state(scene, s)
        H = rec["H_over_a"]
        y = (np.arange(self.cells) + 0.5) * H / self.cells
        Pp = rec["Pp_mean_over_Pext"] + (1.0 - y / H) * (rec["Pp_bottom_over_Pext"] - 1.0)
        return ProfileRecord(s, y, np.full(self.cells, rec["phi_mean"]), Pp)

    def run(self, scene, hooks=(), resume=None):
        hooks = Hooks(hooks)
        hooks.start(self.info(scene))
        profile_at = set(scene.protocol.record_profiles_at)
        strains = record_strains(scene)
        first = 0 if resume is None else int(resume["next_record"])
        for n, s in enumerate(strains[first:], start=first):
            if self.stop_after is not None and n == self.stop_after:
                if self.stop_with is SolverError:
                    raise SolverError(f"Newton did not converge at strain {s:.3g}")
                raise self.stop_with("stopped by the test")
            if self.sleep:
                time.sleep(self.sleep)
            hooks.record(self.state(scene, s))
            if s in profile_at:
                hooks.profile(self.profile(scene, s))
            if self.checkpoint_every and (n + 1) % self.checkpoint_every == 0:
                hooks.checkpoint(
                    {
                        "next_record": n + 1,
                        "strain": np.float64(s),
                        "positions": np.linspace(0.0, s, 5),
                    }
                )


class InterruptedSolver(FakeSolver):
    name = "fake-interrupted"
    stop_after = 12


class FailingSolver(FakeSolver):
    name = "fake-failing"
    stop_after = 12
    stop_with = SolverError


class CrashingSolver(FakeSolver):
    name = "fake-crashing"
    stop_after = 12
    stop_with = ZeroDivisionError


class SlowSolver(FakeSolver):
    """About 0.05 s per record and a checkpoint every 10 records (kill and resume tests)."""

    name = "fake-slow"
    sleep = 0.05
    checkpoint_every = 10


class EndlessSolver(FakeSolver):
    """Records at strains 0, 0.01, 0.02 ... every 0.05 s, until it is stopped (a signal, a
    kill), with a checkpoint every 10 records; a SolverError after ``limit_seconds`` of wall
    time, so that a test waiting for it cannot hang."""

    name = "fake-endless"
    sleep = 0.05
    checkpoint_every = 10
    limit_seconds = 120.0
    strain_step = 0.01

    @classmethod
    def strains(cls, n: int) -> list[float]:
        """The strains of the first ``n`` records."""
        return [k * cls.strain_step for k in range(n)]

    def run(self, scene, hooks=(), resume=None):
        hooks = Hooks(hooks)
        hooks.start(self.info(scene))
        t_end = time.monotonic() + self.limit_seconds
        n = 0 if resume is None else int(resume["next_record"])
        while time.monotonic() < t_end:
            time.sleep(self.sleep)
            hooks.record(self.state(scene, n * self.strain_step))
            n += 1
            if n % self.checkpoint_every == 0:
                hooks.checkpoint({"next_record": n})
        raise SolverError(f"fake-endless was not stopped within {self.limit_seconds} s")


class ExitingSolver(FakeSolver):
    """A plugin that calls ``sys.exit(0)`` in the middle of its run (at its 6th record)."""

    name = "fake-exiting"

    def run(self, scene, hooks=(), resume=None):
        self.calls = 0
        super().run(scene, hooks, resume)

    def state(self, scene, s):
        self.calls += 1
        if self.calls == 6:
            sys.exit(0)
        return super().state(scene, s)


class NoResumeSolver(FakeSolver):
    name = "fake-noresume"

    def run(self, scene, hooks=()):
        super().run(scene, hooks)


class EnsembleSolver(FakeSolver):
    """Three realisations whose heights differ by a few per cent, written as members."""

    name = "fake-ensemble"
    factors = (0.97, 1.0, 1.04)

    def run(self, scene, hooks=()):
        from granflow.hooks import member_hooks

        hooks = Hooks(hooks)
        hooks.start(self.info(scene))
        for k, f in enumerate(self.factors):
            member = Hooks(member_hooks(hooks, k))
            member.start(self.info(scene))
            for s in record_strains(scene):
                rec = self.state(scene, s)
                rec["H_over_a"] *= f
                member.record(rec)
                if s in scene.protocol.record_profiles_at:
                    member.profile(self.profile(scene, s))
            member.finish("complete")


class ResumableEnsemble(FakeSolver):
    """Three realisations with per-member checkpoints; resumes each member where it stopped.

    The pattern a solver with realisations follows: one ``member_hooks`` set per member,
    finished by the solver itself, ``interrupted``/``failed`` when it stops on an exception.
    """

    name = "fake-resumable-ensemble"
    factors = (0.97, 1.0, 1.04)
    checkpoint_every = 10
    stop_member: int | None = None
    stop_at = 25

    def run(self, scene, hooks=(), resume=None):
        from granflow.hooks import member_hooks

        hooks = Hooks(hooks)
        hooks.start(self.info(scene))
        strains = record_strains(scene)
        for k, f in enumerate(self.factors):
            ck = None
            if resume is not None:
                if resume["member_status"].get(k) == "complete":
                    continue
                ck = resume["members"].get(k)
            member = Hooks(member_hooks(hooks, k))
            member.start(self.info(scene))
            first = 0 if ck is None else int(ck["next_record"])
            try:
                for n, s in enumerate(strains[first:], start=first):
                    if k == self.stop_member and n == self.stop_at:
                        raise KeyboardInterrupt
                    rec = self.state(scene, s)
                    rec["H_over_a"] *= f
                    member.record(rec)
                    if s in scene.protocol.record_profiles_at:
                        member.profile(self.profile(scene, s))
                    if (n + 1) % self.checkpoint_every == 0:
                        member.checkpoint({"next_record": n + 1})
            except KeyboardInterrupt:
                member.finish("interrupted", "interrupted")
                raise
            member.finish("complete")


FAKES = {
    cls.name: cls
    for cls in (
        FakeSolver,
        InterruptedSolver,
        FailingSolver,
        CrashingSolver,
        SlowSolver,
        EndlessSolver,
        ExitingSolver,
        NoResumeSolver,
        EnsembleSolver,
        ResumableEnsemble,
    )
}


def register(monkeypatch=None):
    """Make the fake solvers visible to ``registry.get("solver", name)``."""
    original = registry.get

    def get(kind, name):
        if kind in ("solver", "granflow.solvers") and name in FAKES:
            return FAKES[name]
        return original(kind, name)

    if monkeypatch is not None:
        monkeypatch.setattr(registry, "get", get)
    else:
        registry.get = get
    return get


def write_endless(out, limit_seconds: float = 120.0) -> None:
    """The ``write`` script mode: EndlessSolver's records, flushed one by one (a profile every
    10 records), as fast as they can be written, until killed (or ``limit_seconds``)."""
    from granflow import load_scene
    from granflow.runs.store import StoreWriter

    scene = load_scene("dilation", ["engine.solver=fake-endless"])
    solver = EndlessSolver()
    writer = StoreWriter(out, flush_seconds=0.0)
    writer.start(solver.info(scene))
    t_end = time.monotonic() + limit_seconds
    k = 0
    while time.monotonic() < t_end:
        s = k * EndlessSolver.strain_step
        writer.record(solver.state(scene, s))
        if k % 10 == 9:
            writer.profile(solver.profile(scene, s))
        k += 1
    writer.finish("failed", "write_endless was not killed")


if __name__ == "__main__":
    import signal

    signal.signal(signal.SIGINT, signal.default_int_handler)
    register()
    what, *args = sys.argv[1:]
    if args[:1] == ["--at"]:
        at = float(args[1])
        args = args[2:]
        time.sleep(max(0.0, at - time.time()))
    if what == "cli":
        from granflow.cli import main

        sys.exit(main(args))
    if what == "write":
        write_endless(args[0])
        sys.exit(0)
    else:  # run OVERRIDES... OUT
        from granflow import load_scene
        from granflow.runs.run import run

        *overrides, out = args
        scene = load_scene("dilation", ["engine.solver=fake-slow", *overrides])
        run(scene, out, progress=False)
