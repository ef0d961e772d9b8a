"""Near jamming: every step in J_ext over 1e-14..1 either stays below phi_c or fails clearly.

A run must never end ``complete`` with a cell at or above phi_c (the Darcy–Reynolds run
J_ext = 1e-12 -> 1e-11 on 200 cells used to, with 323 cells above phi_c): a BDF step whose
Newton iterate or accepted state has a cell at or above phi_c is cut like a Newton failure, and
a flow whose driving pressure differences are below the round-off of P is refused up front
with a one-line SolverError naming the protocol keys.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import granflow
import granflow.continuum.solver as solver_module
from granflow.continuum.solver import ContinuumEngine
from granflow.errors import SolverError
from granflow.hooks import MemoryHook

PHI_C = 0.80
J_VALUES = [1e-14, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2, 1.0]
PAIRS = list(itertools.permutations(J_VALUES, 2))  # 56 steps, up and down
PROFILES = [0, 1e-4, 1e-3, 0.01, 0.03, 0.1, 0.3, 0.5]


def _run(closure, J_i, J_f, cells=20, strain=0.5, extra=()):
    """``(hook, engine, error)`` of a short run; ``error`` is the SolverError if it failed."""
    scene = granflow.load_scene(
        "dilation",
        [
            f"closure.law={closure}",
            f"protocol.J_initial={J_i!r}",
            f"protocol.J_final={J_f!r}",
            f"engine.cells={cells}",
            f"protocol.strain={strain!r}",
            f"protocol.record_profiles_at={[s for s in PROFILES if s <= strain]!r}",
            *extra,
        ],
    )
    hook, engine = MemoryHook(), ContinuumEngine(scene)
    try:
        engine.run(hook)
    except SolverError as exc:
        return hook, engine, exc
    return hook, engine, None


def _check_outcome(hook, error):
    """Complete with every recorded phi below phi_c (finite, P > 0), or a clear error."""
    if error is not None:
        msg = str(error)
        assert "\n" not in msg
        assert "protocol.J_initial" in msg and "protocol.J_final" in msg, msg
        return
    assert hook.profiles
    for prof in hook.profiles:
        assert np.all(np.isfinite(prof.phi)) and np.all(prof.phi < PHI_C), prof.strain
        assert np.all(np.isfinite(prof.Pp_over_Pext)) and np.all(prof.Pp_over_Pext > 0)
    assert np.all(hook.series["phi_mean"] < PHI_C)


@pytest.mark.parametrize("closure", ["darcy-reynolds", "steady-state"])
@pytest.mark.parametrize(("J_i", "J_f"), PAIRS)
def test_every_step_over_1e_14_to_1_stays_below_phi_c_or_fails_naming_the_keys(closure, J_i, J_f):
    hook, _, error = _run(closure, J_i, J_f)
    _check_outcome(hook, error)
    if error is None and closure == "darcy-reynolds" and max(J_i, J_f) <= 1e-6:
        # the layer is far thinner than the non-local length (H/ell < 3e-3): the exact
        # solution is the uniform relaxation phi_SS(J_f) + (phi_i - phi_SS(J_f)) e^(-s/gamma0)
        # (to 1% of the change, plus the time integration's tolerance: rtol 1e-5 on 1/phi)
        rh = granflow.load_scene("dilation").rheology
        phi_i, phi_f = rh.phi_ss(J_i), rh.phi_ss(J_f)
        tol = 2e-5 * PHI_C
        for prof in hook.profiles:
            ref = phi_f + (phi_i - phi_f) * math.exp(-prof.strain / 0.48)
            assert np.max(np.abs(prof.phi - ref)) <= 1e-2 * abs(phi_i - phi_f) + tol, prof.strain


@pytest.mark.parametrize(("J_i", "J_f"), [(1e-12, 1e-11), (1e-11, 1e-12)])
def test_the_reported_darcy_reynolds_steps_near_jamming_no_longer_pass_phi_c(J_i, J_f):
    """The issue's case: 200 cells, J_ext 1e-12 -> 1e-11 (and back) ended complete with
    phi up to 0.80016; the pressure differences that drive it are below the round-off of
    P = 1e12, so it is refused and the message says why and names the keys."""
    hook, _, error = _run("darcy-reynolds", J_i, J_f, cells=200, strain=1.0)
    _check_outcome(hook, error)
    assert error is not None and "round-off" in str(error)


@pytest.mark.parametrize("jit", [True, False])
def test_steps_reaching_phi_c_are_cut_and_never_accepted(monkeypatch, jit):
    """Without the up-front round-off check this compaction to J_ext = 1e-14 ended complete
    with phi 3.5e-3 above phi_c; the cells at phi_c now cut the step (both step loops) until
    it is too small, and the error names the keys."""
    monkeypatch.setattr(solver_module, "ROUNDOFF_LIMIT", math.inf)
    hook, engine, error = _run(
        "darcy-reynolds", 1e-6, 1e-14, strain=1.0, extra=[f"engine.jit={str(jit).lower()}"]
    )
    _check_outcome(hook, error)
    assert error is not None and "phi_c" in str(error)
    assert engine.counters[1] > 0  # the steps were cut


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    closure=st.sampled_from(["darcy-reynolds", "steady-state"]),
    log_J_i=st.floats(-14.0, 0.0),
    log_J_f=st.floats(-14.0, 0.0),
    cells=st.integers(8, 40),
)
def test_random_steps_near_jamming_stay_below_phi_c_or_fail_naming_the_keys(
    closure, log_J_i, log_J_f, cells
):
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        hook, _, error = _run(closure, 10.0**log_J_i, 10.0**log_J_f, cells=cells, strain=0.3)
    _check_outcome(hook, error)


@pytest.mark.parametrize("J_f", J_VALUES)
def test_a_jammed_start_leaves_phi_c_at_once_or_fails_naming_the_keys(J_f):
    """J_initial = 0 starts at phi_c exactly; every later state is below it."""
    scene = granflow.load_scene(
        "jammed",
        [
            f"protocol.J_final={J_f!r}",
            "engine.cells=20",
            "protocol.strain=0.5",
            f"protocol.record_profiles_at={PROFILES!r}",
        ],
    )
    hook = MemoryHook()
    try:
        ContinuumEngine(scene).run(hook)
    except SolverError as exc:
        _check_outcome(hook, exc)
        return
    assert np.all(hook.profiles[0].phi == pytest.approx(PHI_C, abs=1e-15))
    hook.profiles = hook.profiles[1:]
    hook._rows = hook._rows[1:]
    _check_outcome(hook, None)
