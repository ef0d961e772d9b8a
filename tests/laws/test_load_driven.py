"""The Darcy–Reynolds closure with a load-driven relaxation (``darcy-reynolds-load``): its
kernel and partials, its two limits (``alpha = 0`` is Darcy–Reynolds bit for bit, a large
``alpha`` the steady-state closure) and the property it was built for (after a large
compaction step the response depends on ``t P_f/eta``, not on the strain)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import granflow
from granflow import registry
from granflow.errors import SceneError
from granflow.laws import kernels
from granflow.laws.load_driven import LoadDrivenDarcyReynolds
from granflow.laws.rheology import PowerLaw


def test_it_is_registered_as_a_built_in_closure():
    assert registry.loadable("closure")["darcy-reynolds-load"] is LoadDrivenDarcyReynolds


@pytest.mark.parametrize("alpha", [0.0, 1e-3, 0.5])
def test_the_kernel_gives_the_python_residual_and_partials(alpha):
    kernels.check_kernel(LoadDrivenDarcyReynolds(gamma0=0.3, alpha=alpha))


@settings(max_examples=60, deadline=None)
@given(
    phi=st.floats(0.5, 0.79),
    rate=st.floats(-1.0, 1.0),
    logP=st.floats(0.0, 14.0),
    gamma0=st.floats(0.01, 2.0),
    alpha=st.floats(0.0, 1.0),
)
def test_the_partials_are_the_derivatives_of_the_residual(phi, rate, logP, gamma0, alpha):
    law, rh = LoadDrivenDarcyReynolds(gamma0=gamma0, alpha=alpha), PowerLaw()
    P = float(np.exp(logP))
    F_phi, F_rate, F_P = (float(np.asarray(v)) for v in law.partials(phi, rate, P, rh))

    def F(phi=phi, rate=rate, P=P):
        return float(law.residual(phi, rate, P, rh))

    h = 1e-5  # central differences: truncation ~h^2, round-off ~1e-16/h
    assert F_phi == pytest.approx((F(phi=phi + h) - F(phi=phi - h)) / (2 * h), rel=1e-6, abs=1e-9)
    assert F_rate == pytest.approx(
        (F(rate=rate + h) - F(rate=rate - h)) / (2 * h), rel=1e-6, abs=1e-9
    )
    hP = 1e-4 * P
    fd = (F(P=P + hP) - F(P=P - hP)) / (2 * hP)
    assert F_P == pytest.approx(fd, rel=1e-5, abs=1e-10 / P)


def _run(law, J_f, strain=0.03, **closure):
    over = [f"closure.law={law}", f"protocol.J_final={J_f}", f"protocol.strain={strain}",
            "protocol.first_record=1e-5", "protocol.record_profiles_at=[0.0]"]  # fmt: skip
    over += [f"closure.{k}={v}" for k, v in closure.items()]
    return granflow.run(granflow.load_scene("compaction", over), progress=False)


def test_alpha_zero_is_the_darcy_reynolds_closure_bit_for_bit():
    a = _run("darcy-reynolds", 1e-4, gamma0=0.28)
    b = _run("darcy-reynolds-load", 1e-4, gamma0=0.28, alpha=0.0)
    for name in ("strain", "Pp_bottom_over_Pext", "H_over_a"):
        assert np.array_equal(a.series[name], b.series[name]), name


def test_a_large_alpha_tends_to_the_steady_state_closure():
    ss = _run("steady-state", 1e-3, strain=0.1)
    far = _run("darcy-reynolds-load", 1e-3, strain=0.1, gamma0=0.28, alpha=1e3)
    dr = _run("darcy-reynolds", 1e-3, strain=0.1, gamma0=0.28)
    for s in (0.01, 0.03, 0.1):
        d_far = abs(far.at_strain("H_over_a", s) - ss.at_strain("H_over_a", s))
        d_dr = abs(dr.at_strain("H_over_a", s) - ss.at_strain("H_over_a", s))
        assert d_far < 1e-2 * d_dr, s


def test_where_the_load_term_dominates_the_response_depends_on_t_P_over_eta():
    # alpha/J_f = 10 and 100: the load term dominates both; at equal t P_f/eta the two steps
    # give nearly the same pressure and compaction, at equal strain they do not
    runs = {jf: _run("darcy-reynolds-load", jf, strain=0.01, gamma0=0.28, alpha=1e-3)
            for jf in (1e-4, 1e-5)}  # fmt: skip
    for t in (10.0, 100.0):
        p4, p5 = (runs[jf].at_strain("Pp_bottom_over_Pext", t * jf) for jf in (1e-4, 1e-5))
        assert p4 == pytest.approx(p5, rel=0.1), t
    at_strain = [runs[jf].at_strain("Pp_bottom_over_Pext", 1e-2) for jf in (1e-4, 1e-5)]
    assert at_strain[1] - at_strain[0] > 0.3


def test_a_negative_alpha_is_a_scene_error_naming_the_key():
    with pytest.raises(SceneError, match="alpha"):
        granflow.load_scene("compaction", ["closure.law=darcy-reynolds-load", "closure.alpha=-1"])
