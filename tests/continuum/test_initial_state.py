"""The Darcy–Reynolds pressure at strain 0+ against independent solutions of the elliptic
problem: scipy's solve_bvp in ``y`` (tests/continuum/reference.py) and, where they exist, the
closed forms of :mod:`granflow.continuum.analytic`."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import granflow
from granflow.continuum.analytic import (
    jammed_bottom_pressure,
    jammed_profile,
    linear_bottom_pressure_ratio,
    linear_initial_profile,
    nonlocal_length,
)
from granflow.continuum.solver import initial_state

from .reference import darcy_reynolds_bvp

GAMMA0, K, BETA, R, PHI_C = 0.48, 0.67, 0.44, 6.0, 0.80
J_MAX = 1.0  # phi_SS(J) > 0 up to J ~ 1.5 for this rheology


def _scene(J_i, J_f, H, kappa, closure="darcy-reynolds"):
    return granflow.load_scene(
        "dilation",
        [
            f"closure.law={closure}",
            f"protocol.J_initial={J_i!r}",
            f"protocol.J_final={J_f!r}",
            f"layer.height_over_a={H!r}",
            f"walls.top.kappa={kappa!r}",
        ],
    )


def _richardson_profile(scene, cells):
    """Our strain-0+ profile on ``cells`` cells, Richardson-extrapolated with ``3 cells``
    (every coarse cell centre is a fine one): returns ``y, P, P(0)``."""
    y1, _, P1 = initial_state(scene, cells=cells)
    _, _, P3 = initial_state(scene, cells=3 * cells)
    P = (9.0 * P3[1::3] - P1) / 8.0
    b1 = (9.0 * P1[0] - P1[1]) / 8.0
    b3 = (9.0 * P3[0] - P3[1]) / 8.0
    return y1, P, (9.0 * b3 - b1) / 8.0


def _cells_for(H, J_i, J_f):
    ell = min(nonlocal_length(J_i, GAMMA0, K, BETA, R), nonlocal_length(J_f, GAMMA0, K, BETA, R))
    return int(min(max(12.0 * H / min(ell, H), 40), 60_000))


def _check_against_bvp(J_i, factor, H_over_ell, kappa):
    J_f = min(J_i * factor, J_MAX)
    H = H_over_ell * nonlocal_length(J_i, GAMMA0, K, BETA, R)
    scene = _scene(J_i, J_f, H, kappa)
    phi_i = scene.phi_initial
    try:
        ref = darcy_reynolds_bvp(H, phi_i, 1 / J_i, 1 / J_f, kappa, R, GAMMA0, PHI_C, K, BETA)
    except RuntimeError as exc:  # the reference, not the solver, failed
        pytest.skip(f"solve_bvp found no reference solution: {exc}"[:200])
    y, P, P0 = _richardson_profile(scene, _cells_for(H, J_i, J_f))
    assert P0 / ref(0.0) == pytest.approx(1.0, abs=1e-4)
    assert np.max(np.abs(P / ref(y) - 1.0)) < 1e-4


REDUCED = [
    (1e-4, 1e-3, 1e-2, 0.0),
    (1e-4, 1e3, 1.0, 3 * math.pi),
    (1e-2, 1e2, 1.0, 0.0),
    (1e-2, 1e-3, 1.0, 0.0),
    (1e-1, 1e-3, 1e-2, 1e3),
    (1e-1, 10.0, 1e2, 1e3),
    (1e-1, 10.0, 1.0, 0.0),
    (1e-2, 1e-1, 10.0, 3 * math.pi),
]
FULL = list(
    itertools.product(
        [1e-4, 1e-3, 1e-2, 1e-1], [1e-3, 1e-1, 10.0, 1e3], [1e-2, 1.0, 1e2], [0.0, 3 * math.pi, 1e3]
    )
)


@pytest.mark.parametrize(("J_i", "factor", "H_over_ell", "kappa"), REDUCED)
def test_strain0_pressure_solves_the_darcy_reynolds_elliptic_problem(
    J_i, factor, H_over_ell, kappa
):
    _check_against_bvp(J_i, factor, H_over_ell, kappa)


@pytest.mark.slow
def test_strain0_pressure_solves_the_elliptic_problem_over_the_whole_range(full_checks):
    """J_i 1e-4..1e-1, steps of a factor 1e-3..1e3, H/ell 1e-2..1e2, kappa 0..1e3 (reduced
    form: every 16th case)."""
    cases = FULL if full_checks else FULL[::16]
    failures, no_reference = [], 0
    for case in cases:
        try:
            _check_against_bvp(*case)
        except pytest.skip.Exception:
            no_reference += 1
        except AssertionError as exc:
            failures.append(f"{case}: {str(exc).splitlines()[0]}")
    assert not failures, "\n".join(failures)
    assert no_reference <= len(cases) // 10


# ----------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("H_over_ell", [0.1, 1.0, 5.0])
@pytest.mark.parametrize("kappa", [0.0, 3 * math.pi, 1e3])
def test_small_step_profile_is_the_linear_cosh_profile(H_over_ell, kappa):
    J_i = 1e-3
    J_f = J_i * (1 + 1e-4)
    ell = nonlocal_length(J_i, GAMMA0, K, BETA, R)
    H = H_over_ell * ell
    scene = _scene(J_i, J_f, H, kappa)
    y, P, P0 = _richardson_profile(scene, 200)
    lin = linear_initial_profile(y, J_i, J_f, H, ell, kappa, scene.phi_initial, R)
    # compare the disturbances P - 1/J_i, which the linear theory gets to O(dJ/J)
    scale = 1 / J_f - 1 / J_i
    assert np.max(np.abs((P - lin) / scale)) < 1e-3
    ratio = linear_bottom_pressure_ratio(J_i, J_f, H, ell, kappa, scene.phi_initial, R)
    assert (P0 * J_f - 1) / (ratio - 1) == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("H", [1.0, 33.0, 1000.0])
@pytest.mark.parametrize("kappa", [0.0, 3 * math.pi, 1e3])
def test_jammed_start_matches_the_closed_form_for_beta_one_half(H, kappa):
    scene = granflow.load_scene(
        "jammed", [f"walls.top.kappa={kappa!r}", f"layer.height_over_a={H!r}"]
    )
    J_f = scene.protocol.J_final
    A = R * K / scene.closure.gamma0
    y, P, P0 = _richardson_profile(scene, 400)
    ref0 = jammed_bottom_pressure(H, J_f, A, kappa, PHI_C, R)
    assert P0 / ref0 == pytest.approx(1.0, abs=1e-6)
    assert np.max(np.abs(P / jammed_profile(y, math.sqrt(ref0), A) - 1)) < 1e-4
