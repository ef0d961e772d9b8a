"""The step loop is compiled once for all laws: a new law costs only its own kernel."""

from __future__ import annotations

import os
import subprocess
import sys
from typing import NamedTuple

import attrs
import numpy as np
import pytest

import granflow
from granflow.continuum import stepper
from granflow.continuum.solver import ContinuumEngine
from granflow.hooks import MemoryHook
from granflow.laws.closures import DarcyReynolds

LAWS = [
    [],
    ["closure.law=steady-state"],
    ["closure.law=darcy-reynolds-phi", "closure.alpha=1"],
    ["drag.law=hindered", "drag.n=3"],
]
SHORT = ["protocol.strain=0.5", "protocol.record_profiles_at=[0, 0.5]", "engine.cells=20"]


def run(overrides):
    hook = MemoryHook()
    ContinuumEngine(granflow.load_scene("dilation", SHORT + overrides)).run(hook)
    return hook


def test_two_closures_and_two_plugins_share_one_compiled_step_loop():
    pytest.importorskip("granflow_gamma0_phi")
    pytest.importorskip("granflow_hindered_drag")
    for overrides in LAWS:
        run(overrides)
    assert len(stepper.advance_targets.signatures) == 1


class ScaledParameters(NamedTuple):
    gamma0: float
    scale: float


def test_a_law_with_its_own_parameter_type_runs_on_the_same_compiled_loop():
    from numba import njit

    @njit
    def scaled_kernel(p, c):  # Darcy–Reynolds with gamma0 * scale
        for i in range(c.phi.size):
            g = p.gamma0 * p.scale
            c.F[i] = c.phi[i] - c.phi_ss[i] + g * c.phidot[i]
            c.F_phi[i] = 1.0
            c.F_phidot[i] = g
            c.F_P[i] = -c.dphi_ss_dlogP[i] / c.P[i]

    @attrs.frozen
    class Scaled(DarcyReynolds):
        kernel = scaled_kernel
        Parameters = ScaledParameters
        scale: float = 1.0

        def kernel_parameters(self):
            return ScaledParameters(self.gamma0 / 2.0, 2.0)

    run([])
    sc = granflow.load_scene("dilation", SHORT)
    hook = MemoryHook()
    ContinuumEngine(attrs.evolve(sc, closure=Scaled(gamma0=sc.closure.gamma0))).run(hook)
    assert len(stepper.advance_targets.signatures) == 1
    assert np.array_equal(hook.series["phi_mean"], run([]).series["phi_mean"])


def test_kernel_parameters_that_are_not_floats_are_refused_naming_the_law():
    @attrs.frozen
    class Plain(DarcyReynolds):
        def kernel_parameters(self):
            return (self.gamma0,)

    sc = granflow.load_scene("dilation", SHORT)
    with pytest.raises(TypeError, match="Plain.kernel_parameters.*NamedTuple of floats"):
        ContinuumEngine(attrs.evolve(sc, closure=Plain())).run(MemoryHook())


FRESH_PROCESS = """
import granflow
from granflow.continuum import kernels, stepper
from granflow.continuum.solver import ContinuumEngine
from granflow.laws import compiled
from granflow.hooks import MemoryHook
from numba.core.registry import CPUDispatcher
sc = granflow.load_scene("dilation", {short!r})
ContinuumEngine(sc).run(MemoryHook())
for module in (kernels, stepper, compiled):
    for name, f in vars(module).items():
        if isinstance(f, CPUDispatcher) and f.stats.cache_misses:
            print(module.__name__, name, dict(f.stats.cache_misses))
"""


def test_a_second_process_loads_the_loop_and_kernels_from_numbas_cache():
    run([])  # this process compiled (or loaded) and saved everything the run needs
    code = FRESH_PROCESS.format(short=SHORT)
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout == "", f"compiled again in a fresh process:\n{out.stdout}"
