"""Helpers of the study tests: small continuum step responses at a known closure, and run
stores written like the particle engine's (series, profiles, kept states at the step,
realisations) without running particles."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import granflow

sys.path.insert(0, str(Path(__file__).parent))

from study_helpers import SMALL, STEPS


@pytest.fixture
def step_run():
    """``step_run(kind, gamma0, *overrides)``: a continuum run (in memory) of a small
    dilation (J 1.6e-3 -> 0.1) or compaction (1e-2 -> 1e-3) at ``gamma0``."""

    def make(kind: str, gamma0: float, *overrides: str):
        name, extra = STEPS[kind]
        scene = granflow.load_scene(name, [*SMALL, *extra, f"closure.gamma0={gamma0}", *overrides])
        return granflow.run(scene, progress=False)

    return make


@pytest.fixture
def particle_store(tmp_path):
    """``particle_store(name, series, profiles, scene_dict, states=None, members=None)``:
    a run store written as the particle engine writes one (``solver = "particles"``).

    ``series``: dict of arrays (the engine's series names); ``profiles``: list of
    ``(strain, y, phi, Pp)``; ``states``: a state dict kept at the step (or None). With
    ``members``: a list of ``(series, profiles, state)``, one realisation each, the root
    holding their mean and standard error as the engine's stores do.
    """
    from granflow.hooks import ProfileRecord, RunInfo
    from granflow.runs.writer import StoreWriter, write_member_mean

    def write(writer, scene, series, profiles, state):
        n = max((len(p[1]) for p in profiles), default=1)
        writer.start(
            RunInfo(
                solver="particles",
                scene=scene,
                profile_length=n,
                profile_strains=tuple(p[0] for p in profiles),
            )
        )
        names = list(series)
        for i in range(len(series["strain"])):
            writer.record({k: float(series[k][i]) for k in names})
        for s, y, phi, P in profiles:
            writer.profile(ProfileRecord(float(s), np.asarray(y), np.asarray(phi), np.asarray(P)))
        if state is not None:
            writer.keep_state(0.0, state)
        writer.finish("complete")

    def make(name, series=None, profiles=(), scene=None, state=None, members=None):
        path = tmp_path / name
        if members is None:
            write(StoreWriter(path), scene, series, list(profiles), state)
            return path
        root = StoreWriter(path)
        first = members[0]
        n = max((len(p[1]) for p in first[1]), default=1)
        root.start(RunInfo(solver="particles", scene=scene, profile_length=n))
        for k, (ser, prof, st) in enumerate(members):
            write(root.for_member(k), scene, ser, list(prof), st)
        write_member_mean(path)
        root.finish("complete")
        return path

    return make
