"""Particle stresses with lubrication: stresslets, method of planes, the discrete balance."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.particles import measure
from granflow.particles.lubrication import pair_resistance, pair_strain_force
from granflow.particles.solver import Simulation, profile_length

from .conftest import small_scene

J = 1e-2  # P_ext = 100 in engine units

#: the contact models the identities must hold for: the default (frozen lubrication as the
#: contact dashpot, shifted gap functions), LF_DEM's relaxation-time dashpot, the unshifted gap
#: functions, and both
CONTACT_MODELS = {
    "default": {},
    "relaxation_time": {"particles.contact_damping": "relaxation_time"},
    "unshifted": {"particles.lubrication_shift": False},
    "lf_dem": {
        "particles.contact_damping": "relaxation_time",
        "particles.contact_relaxation_time": 5e-4,
        "particles.lubrication_shift": False,
    },
}


@pytest.fixture(scope="module", params=list(CONTACT_MODELS))
def lub_sim(request):
    """N = 80 at J = 1e-2 with lubrication, sheared 0.3 after the preparation (each contact
    model)."""
    over = {"particles.lubrication": True, "engine.skin": 0.7, **CONTACT_MODELS[request.param]}
    sim = Simulation(small_scene(**over))
    sim.compress()
    sim.advance_to(0.3, J)
    return sim


def _gap_options(sim):
    """The gap-function options of ``sim``'s solve (its contact model at its ``k_n``)."""
    return {"continuous": sim._lubrication_shift(), "contact_lub": sim._contact_lub()}


def _branches(sim):
    lay = sim.layout
    r = sim.pos[sim.pairs[:, 1]] - sim.pos[sim.pairs[:, 0]]
    r[:, 0] -= lay.width * np.rint(r[:, 0] / lay.width)
    s = sim.radii[sim.pairs[:, 0]] + sim.radii[sim.pairs[:, 1]]
    return r, np.hypot(r[:, 0], r[:, 1]), s


def test_discrete_balance_closes_to_round_off_with_contact_plus_lubrication_forces(lub_sim):
    """P(y) - P(H^-) = -(1/l_x) sum_{y_i > y} f^D_y,i on every line between the disks, with the
    Stokes drag f^D = -6 pi a_i (U_i - U_inf) of the lubricated solve and the planes summing
    contact plus lubrication pair forces; without the lubrication forces it does not close."""
    sim = lub_sim
    lay = sim.layout
    _, f_con = sim.contact_forces()
    f_lub = sim.lubrication_forces(J)
    u_na, _ = sim.last_lubricated_solve
    drag_y = -sim.c_t[: lay.n_mobile] * u_na[:, 1]  # U_inf has no y component
    y = sim.pos[: lay.n_mobile, 1]
    ys = np.sort(y)
    lines = np.append(0.5 * (ys[1:] + ys[:-1]), 0.5 * (sim.H + ys[-1]))
    expected = np.array([-drag_y[y > yl].sum() / lay.width for yl in lines[:-1]])
    P = measure.method_of_planes(sim.pos, sim.pairs, f_con + f_lub, lay.width, lines)
    err = np.abs(P[:-1] - P[-1] - expected).max()
    assert err < 1e-10 / J
    P_con = measure.method_of_planes(sim.pos, sim.pairs, f_con, lay.width, lines)
    assert np.abs(P_con[:-1] - P_con[-1] - expected).max() > 1e-2 / J  # lubrication matters


def test_recorded_stresses_add_the_hydrodynamic_stresslets_of_both_spheres_of_every_pair(lub_sim):
    """P_p = (sum r_y F^C_y - sum (S^i_yy + S^j_yy))/(l_x H), tau = (-sum r_y F^C_x + sum
    (S^i_xy + S^j_xy))/(l_x H) with the stresslets -R_SU U' + R_SE:E_inf of the solve; they equal
    the contact-distance dipoles of the lubrication forces (the former approximation) to
    round-off; P_p at the bottom from the planes of F^C + F^L."""
    sim = lub_sim
    lay = sim.layout
    _, f_con = sim.contact_forces()
    f_lub = sim.lubrication_forces(J)
    st = sim.last_lubricated_stresslets
    r, d, s = _branches(sim)
    n = r / d[:, None]
    area = lay.width * sim.H
    rec = sim.measure(J)
    Pp = ((r[:, 1] * f_con[:, 1]).sum() - (st[:, 2] + st[:, 5]).sum()) / area * J
    tau = (-(r[:, 1] * f_con[:, 0]).sum() + (st[:, 1] + st[:, 4]).sum()) / area * J
    assert rec["Pp_mean_over_Pext"] == pytest.approx(Pp, rel=1e-12)
    assert rec["tau_virial_over_Pext"] == pytest.approx(tau, rel=1e-12)
    Pp_dip = ((r[:, 1] * f_con[:, 1]).sum() + (s * n[:, 1] * f_lub[:, 1]).sum()) / area * J
    sym_yx = 0.5 * s * (n[:, 1] * f_lub[:, 0] + n[:, 0] * f_lub[:, 1])
    tau_dip = -((r[:, 1] * f_con[:, 0]).sum() + sym_yx.sum()) / area * J
    assert Pp == pytest.approx(Pp_dip, rel=1e-11)
    assert tau == pytest.approx(tau_dip, rel=1e-11)
    ymin = sim.pos[: lay.n_mobile, 1].min()
    p_bot = measure.method_of_planes(
        sim.pos, sim.pairs, f_con + f_lub, lay.width, np.array([0.5 * ymin])
    )[0]
    assert rec["Pp_bottom_over_Pext"] == pytest.approx(p_bot * J, rel=1e-12)
    # the lubrication part is a large share of P_p here (not a no-op); with the relaxation-time
    # dashpot (about 100 times weaker in contact) a small one: 0.5 % at t_r = 1e-3
    c_only = (r[:, 1] * f_con[:, 1]).sum() / area * J
    share = 0.1 if sim._contact_lub() < 0 else 1e-3
    assert abs(Pp - c_only) > share * abs(Pp)


def test_each_pair_stresslet_sum_is_the_dipole_of_the_engine_lubrication_force(lub_sim):
    """Pair by pair, wall pairs included, S^i + S^j = -(a_i + a_j) sym(n (x) F^L_j) with F^L from
    the engine's force kernel: the stresslets see the same wall-disk velocities (bottom at rest,
    top wall (gammadot H, v_y), no rotation) and the same gap functions as the forces."""
    sim = lub_sim
    lay = sim.layout
    f_lub = sim.lubrication_forces(J)
    st = sim.last_lubricated_stresslets
    r, d, s = _branches(sim)
    n = r / d[:, None]
    dip = np.column_stack(
        [
            -s * n[:, 0] * f_lub[:, 0],
            -0.5 * s * (n[:, 0] * f_lub[:, 1] + n[:, 1] * f_lub[:, 0]),
            -s * n[:, 1] * f_lub[:, 1],
        ]
    )
    got = st[:, :3] + st[:, 3:]
    np.testing.assert_allclose(got, dip, rtol=1e-10, atol=1e-11 * np.abs(dip).max())
    wall = (sim.pairs >= lay.n_mobile).any(axis=1)
    assert np.count_nonzero(np.abs(st[wall]).sum(axis=1)) >= 5  # wall pairs are active
    assert not np.any(st[(sim.pairs >= lay.n_mobile).all(axis=1)])  # wall-wall: nothing


def test_stresslet_power_minus_force_power_is_the_lubrication_dissipation_of_the_solve(lub_sim):
    """At the solved velocities, sum_pairs S:E_inf - sum_pairs (F^L.U' + T^L.W') equals the
    lubrication dissipation sum_pairs (V + W_E)^T R (V + W_E) (motion relative to the affine
    straining at contact distance), computed pair by pair from the resistance blocks with the
    wall disks' velocities built here; the stresslet power is positive (they resist the shear)."""
    sim = lub_sim
    lay = sim.layout
    sim.lubrication_forces(J)
    st = sim.last_lubricated_stresslets
    u_na, v_y = sim.last_lubricated_solve
    n_all = sim.pos.shape[0]
    v = np.zeros((n_all, 3))
    v[: lay.n_mobile] = u_na
    v[lay.n_mobile :, 0] = -sim.pos[lay.n_mobile :, 1]
    v[lay.top_start :, 0] += sim.H
    v[lay.top_start :, 1] = v_y
    v[lay.n_mobile :, 2] = 0.5
    e2 = np.array([[0.0, 0.5], [0.5, 0.0]])
    s_power = 2.0 * 0.5 * (st[:, 1] + st[:, 4]).sum()  # S:E = 2 S_xy E_xy
    f_power = dissipation = 0.0
    for i, j in sim.pairs:
        if i >= lay.n_mobile and j >= lay.n_mobile:
            continue
        dvec = sim.pos[j] - sim.pos[i]
        dvec[0] -= lay.width * np.rint(dvec[0] / lay.width)
        blk = pair_resistance(sim.radii[i], sim.radii[j], *dvec, **_gap_options(sim))
        fe = pair_strain_force(sim.radii[i], sim.radii[j], *dvec, **_gap_options(sim))
        vp = np.concatenate([v[i], v[j]])
        f_power += (-blk @ vp + fe) @ vp
        w = np.zeros(6)
        w[3:5] = (sim.radii[i] + sim.radii[j]) * e2 @ (dvec / np.hypot(*dvec))
        dissipation += (vp + w) @ blk @ (vp + w)
    assert s_power > 0 and dissipation > 0
    assert s_power - f_power == pytest.approx(dissipation, rel=1e-10)
    # (and with another contact model's gap functions it does not close: not a no-op)
    other = dict(_gap_options(sim))
    other["contact_lub"] = -1.0 if other["contact_lub"] >= 0 else 10.0
    diss2 = f2 = 0.0
    for i, j in sim.pairs:
        if i >= lay.n_mobile and j >= lay.n_mobile:
            continue
        dvec = sim.pos[j] - sim.pos[i]
        dvec[0] -= lay.width * np.rint(dvec[0] / lay.width)
        blk = pair_resistance(sim.radii[i], sim.radii[j], *dvec, **other)
        fe = pair_strain_force(sim.radii[i], sim.radii[j], *dvec, **other)
        vp = np.concatenate([v[i], v[j]])
        f2 += (-blk @ vp + fe) @ vp
        w = np.zeros(6)
        w[3:5] = (sim.radii[i] + sim.radii[j]) * e2 @ (dvec / np.hypot(*dvec))
        diss2 += (vp + w) @ blk @ (vp + w)
    assert abs(s_power - f2 - diss2) > 1e-6 * dissipation


def test_stresslet_and_planes_profiles_differ_only_by_the_lubrication_gap_term(lub_sim):
    """Slab stresslets total the recorded P_p; the planes profile totals the centre-branch
    virial of F^C + F^L; their difference is sum (s - r) n_y F^L_y exactly (small: lubricated
    gaps are short where the force is large), and interior slabs agree within the noise. The
    lubrication stresslets binned by sphere differ from the old radius-shared dipoles only by
    the split of the shear and rotation terms between the two spheres: a small change."""
    sim = lub_sim
    lay = sim.layout
    _, f_con = sim.contact_forces()
    f_lub = sim.lubrication_forces(J)
    r, d, s = _branches(sim)
    _, _, sl, mp = sim.profiles(J)
    dy = np.diff(measure.slab_edges(sim.H, max_slabs=profile_length(sim.scene)))
    rec = sim.measure(J)
    sl_total = (sl * dy).sum() / sim.H
    mp_total = (mp * dy).sum() / sim.H
    assert sl_total == pytest.approx(rec["Pp_mean_over_Pext"], rel=1e-12)
    syy, _ = measure.virial_sums(sim.pos, sim.pairs, f_con + f_lub, lay.width)
    assert mp_total == pytest.approx(syy / (lay.width * sim.H) * J, rel=1e-12)
    gap = ((s - d) * r[:, 1] / d * f_lub[:, 1]).sum() / (lay.width * sim.H) * J
    assert sl_total - mp_total == pytest.approx(gap, rel=1e-9, abs=1e-12)
    assert abs(gap) < 0.02 * abs(sl_total)
    inner = slice(1, len(sl) - 1)
    assert np.abs(sl[inner] - mp[inner]).mean() < 0.35 * np.abs(mp[inner]).mean()
    edges = measure.slab_edges(sim.H, max_slabs=profile_length(sim.scene))
    fd = measure.contact_distance_forces(sim.pos, sim.radii, sim.pairs, f_lub, lay.width)
    old, _ = measure.slab_stress(sim.pos, sim.radii, sim.pairs, fd, lay.width, edges)
    new = measure.slab_stresslets(sim.pos, sim.pairs, sim.last_lubricated_stresslets, lay.width,
                                  edges)  # fmt: skip
    assert (new * dy).sum() == pytest.approx((old * dy).sum(), rel=1e-11)
    change = np.abs(new - old).max() * J / np.abs(sl).max()  # profiles are over P_ext
    assert 1e-6 < change < 0.05


def test_one_lubricated_pair_stresslet_is_its_symmetric_dipole_at_contact_distance():
    """A pair 2.2 apart (radii 1), force F on j: yy sum = 2 n_y F_y, yx sum = sym part only."""
    pos = np.array([[0.0, 0.0], [2.2 * 0.6, 2.2 * 0.8]])
    radii = np.array([1.0, 1.0])
    pairs = np.array([[0, 1]])
    f = np.array([[3.0, -5.0]])
    syy, syx = measure.dipole_sums(pos, radii, pairs, f, 50.0)
    assert syy == pytest.approx(2.0 * 0.8 * -5.0, rel=1e-14)
    assert syx == pytest.approx(2.0 * 0.5 * (0.8 * 3.0 + 0.6 * -5.0), rel=1e-14)
    f_dip = measure.contact_distance_forces(pos, radii, pairs, f, 50.0)
    ry = pos[1, 1] - pos[0, 1]
    assert ry * f_dip[0, 1] == pytest.approx(syy, rel=1e-14)


def test_without_lubrication_the_records_are_the_contact_virial_bit_for_bit(sheared_sim):
    """Lubrication off: P_p, tau and the planes are the contact sums alone, exactly."""
    sim = sheared_sim
    lay = sim.layout
    _, f_con = sim.contact_forces()
    syy, syx = measure.virial_sums(sim.pos, sim.pairs, f_con, lay.width)
    # measure() resets the max overlap of the shared fixture: keep it
    kept = sim.control.tune.record_max
    rec = sim.measure(J)
    sim.control.tune.record_max = kept
    area = lay.width * sim.H
    assert rec["Pp_mean_over_Pext"] == syy / area / (1.0 / J)
    assert rec["tau_virial_over_Pext"] == -syx / area / (1.0 / J)
    edges = measure.slab_edges(sim.H, max_slabs=profile_length(sim.scene))
    sl, mp = measure.slab_stress(sim.pos, sim.radii, sim.pairs, f_con, lay.width, edges)
    _, _, sl2, mp2 = sim.profiles(J)
    assert (sl2 == sl * J).all() and (mp2 == mp * J).all()
