"""Errors of the continuum solve name their cause: the plugin law (registered name and class)
that raised, returned the wrong shape or NaN, or the scene key whose value cannot work."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

import granflow
from granflow.continuum.solver import ContinuumEngine, initial_state
from granflow.errors import SceneError, SolverError
from granflow.hooks import MemoryHook
from granflow.laws.closures import Closure, DarcyReynolds
from granflow.laws.drags import Drag
from granflow.laws.rheology import PowerLaw

# ----------------------------------------------------------------------------- plugin laws


@attrs.frozen
class RaisingClosure(DarcyReynolds):
    name = "raising-closure"

    def residual(self, phi, phidot, P, rheology):
        raise ValueError("gamma0 table lookup out of range")


@attrs.frozen
class WrongShapeClosure(DarcyReynolds):
    name = "wrong-shape-closure"

    def residual(self, phi, phidot, P, rheology):
        return np.zeros(np.size(phi) + 1)


@attrs.frozen
class NanClosure(DarcyReynolds):
    name = "nan-closure"

    def residual(self, phi, phidot, P, rheology):
        return np.full(np.shape(phi), np.nan)


@attrs.frozen
class NanLaterClosure(Closure):
    """Residual only (default partials): NaN once the layer has dilated below phi = 0.75."""

    name = "nan-later-closure"

    def residual(self, phi, phidot, P, rheology):
        F = 0.48 * np.asarray(phidot) + phi - rheology.phi_ss_of_P(P)
        return np.where(np.asarray(phi) < 0.75, np.nan, F)


@attrs.frozen
class BadPartialsClosure(DarcyReynolds):
    name = "bad-partials-closure"

    def partials(self, phi, phidot, P, rheology):
        return np.ones_like(phi)


@attrs.frozen
class NanRheology(PowerLaw):
    """phi_SS is NaN above J = 0.05 (reached during the dilation J 1.6e-3 -> 0.1)."""

    name = "nan-rheology"

    def phi_ss(self, J):
        J = np.asarray(J, dtype=float)
        return np.where(J > 0.05, np.nan, super().phi_ss(J))


@attrs.frozen
class NanBandRheology(PowerLaw):
    """phi_SS(1/P) is NaN for 10.01 < P < 20 only: passed through during the solve, not at
    the scene's J_ext values (the closure calling it gets the NaN; the rheology is named)."""

    name = "nan-band-rheology"

    def phi_ss_of_P(self, P):
        P = np.asarray(P, dtype=float)
        return np.where((P > 10.01) & (P < 20.0), np.nan, super().phi_ss_of_P(P))


@attrs.frozen
class RaisingMuRheology(PowerLaw):
    name = "raising-mu-rheology"

    def mu(self, J):
        raise ZeroDivisionError("mu fit undefined")


@attrs.frozen
class PhiDrag(Drag):
    """A phi-dependent resistance ``R = 6 (1 + phi)``, with a chosen defect."""

    name = "phi-drag"
    defect: str = "none"

    def resistance(self, phi):
        phi = np.asarray(phi, dtype=float)
        if self.defect == "raise":
            raise RuntimeError("drag table missing")
        if self.defect == "shape":
            return np.ones(3)
        if self.defect == "nan":
            return np.full(phi.shape, np.nan)
        if self.defect == "negative":
            return -6.0 * (1.0 + phi)
        return 6.0 * (1.0 + phi)

    def dresistance_dphi(self, phi):
        return np.full(np.shape(phi), 6.0)


@attrs.frozen
class ConstantNanDrag(Drag):
    name = "constant-nan-drag"

    @property
    def is_constant(self):
        return True

    def resistance(self, phi):
        return np.full(np.shape(phi), np.nan)


def _scene(**laws):
    base = granflow.load_scene("dilation", ["engine.cells=20", "protocol.strain=5"])
    return attrs.evolve(base, **laws)


def _solve(scene):
    ContinuumEngine(scene).run(MemoryHook())


def _label(section, law):
    cls = type(law)
    return f"{section} law '{law.name}' ({cls.__module__}.{cls.__qualname__}"


CASES = [
    ("closure", RaisingClosure(), r"raised ValueError in residual: gamma0 table lookup"),
    ("closure", WrongShapeClosure(), r"shape \(21,\) from residual for 20 cells"),
    ("closure", NanClosure(), r"returned NaN from residual at phi = 0\.76"),
    ("closure", NanLaterClosure(), r"returned NaN from residual at phi = 0\.74"),
    ("closure", BadPartialsClosure(), r"from partials; expected the three arrays"),
    ("rheology", NanRheology(), r"returned NaN from phi_ss at J = 0\.1 "),
    ("rheology", NanBandRheology(), r"returned NaN from phi_ss_of_P at phi = "),
    ("rheology", RaisingMuRheology(), r"raised ZeroDivisionError in mu: mu fit undefined"),
    ("drag", PhiDrag(defect="raise"), r"raised RuntimeError in resistance: drag table"),
    ("drag", PhiDrag(defect="shape"), r"shape \(3,\) from resistance"),
    ("drag", PhiDrag(defect="nan"), r"returned NaN from resistance"),
    ("drag", PhiDrag(defect="negative"), r"gives R = -10\.56\d*, .*expected a finite resistance"),
    ("drag", ConstantNanDrag(), r"returned NaN from resistance"),
]


@pytest.mark.parametrize(("section", "law", "what"), CASES, ids=lambda c: getattr(c, "name", c))
def test_a_faulty_plugin_law_gives_a_one_line_solver_error_naming_it(section, law, what):
    with pytest.raises(SolverError) as err:
        _solve(_scene(**{section: law}))
    msg = str(err.value)
    assert "\n" not in msg
    assert _label(section, law) in msg, msg
    assert err.value.exit_code == 3  # the CLI's exit status for a SolverError
    import re

    assert re.search(what, msg), msg


def test_a_correct_phi_dependent_drag_plugin_runs_on_the_python_path():
    hook = MemoryHook()
    ContinuumEngine(_scene(drag=PhiDrag())).run(hook)
    assert np.all(np.isfinite(hook.series["H_over_a"]))


@pytest.mark.parametrize("law", [NanClosure(), RaisingClosure()], ids=lambda c: c.name)
def test_the_initial_pressure_of_a_faulty_closure_names_it_not_no_consistent_pressure(law):
    with pytest.raises(SolverError) as err:
        initial_state(_scene(closure=law))
    assert _label("closure", law) in str(err.value)
    assert "no consistent initial pressure" not in str(err.value)


@attrs.frozen
class NoSolution(Closure):
    """A closure whose constraint has no root: ``F = 1 + P`` never vanishes."""

    name = "no-solution"

    def residual(self, phi, phidot, P, rheology):
        return 1.0 + np.asarray(P) + 0.0 * np.asarray(phidot)


def test_no_consistent_initial_pressure_names_the_closure_and_the_protocol_keys():
    with pytest.raises(SolverError, match="no consistent initial pressure") as err:
        initial_state(_scene(closure=NoSolution()))
    msg = str(err.value)
    assert _label("closure", NoSolution()) in msg
    assert "protocol.J_initial = 0.0016" in msg and "protocol.J_final = 0.1" in msg


# ----------------------------------------------------------------------------- scene keys


def test_a_drag_resistance_too_small_for_double_precision_is_named():
    """R = 1e-12: the layer's pressure differences are below the round-off of P; the message
    names drag.resistance (it used to say only "no consistent initial pressure")."""
    scene = granflow.load_scene("dilation", ["drag.resistance=1e-12"])
    with pytest.raises(SolverError, match=r"drag\.resistance = 1e-12") as err:
        _solve(scene)
    assert "round-off" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(SolverError, match=r"drag\.resistance = 1e-12"):
        initial_state(scene)


@pytest.mark.parametrize("step", [1e-300, 1e-13])
def test_a_fixed_step_too_small_to_advance_is_named_not_told_to_get_smaller(step):
    with pytest.raises(SceneError, match=r"engine\.fixed_step") as err:
        granflow.load_scene("dilation", [f"engine.fixed_step={step!r}"])
    msg = str(err.value)
    assert "too small to advance" in msg and "smaller" not in msg
    assert f"{50 / step:.3g} steps" in msg


def test_a_fixed_step_of_a_short_run_is_still_accepted():
    scene = granflow.load_scene(
        "dilation",
        [
            "engine.fixed_step=1e-9",
            "protocol.strain=1e-6",
            "protocol.first_record=1e-7",
            "protocol.record_profiles_at=[0, 1e-6]",
            "engine.cells=10",
        ],
    )
    hook = MemoryHook()
    ContinuumEngine(scene).run(hook)
    assert math.isclose(hook.series["strain"][-1], 1e-6)
