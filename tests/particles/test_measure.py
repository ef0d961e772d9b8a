"""Stresses: the discrete force balance, method of planes against slabs, area fractions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granflow.particles import measure


def test_discrete_balance_pressure_difference_equals_the_drag_of_the_disks_above(sheared_sim):
    """P(y) - P(H^-) = -(1/l_x) sum_{y_i > y} f^D_y,i (f^D: drag force on disk i), to
    round-off, on every line between the walls."""
    sim = sheared_sim
    lay = sim.layout
    force, fpair = sim.contact_forces()
    drag = measure.drag_forces(force, sim.pos, sim.c_t, lay.n_mobile)
    y = sim.pos[: lay.n_mobile, 1]
    ys = np.sort(y)
    lines = np.append(0.5 * (ys[1:] + ys[:-1]), 0.5 * (sim.H + ys[-1]))
    P = measure.method_of_planes(sim.pos, sim.pairs, fpair, lay.width, lines)
    scale = 1.0 / 1e-2  # P_ext
    for k, yl in enumerate(lines[:-1]):
        expected = -drag[y > yl, 1].sum() / lay.width
        assert P[k] - P[-1] == pytest.approx(expected, abs=1e-9 * scale)
    assert np.abs(drag[:, 1]).max() > 1e-3 * scale  # the balance is not trivially zero


def test_slab_stresslets_and_method_of_planes_hold_the_same_total_virial(sheared_sim):
    sim = sheared_sim
    lay = sim.layout
    _, fpair = sim.contact_forces()
    edges = measure.slab_edges(sim.H)
    sl, mp = measure.slab_stress(sim.pos, sim.radii, sim.pairs, fpair, lay.width, edges)
    syy, _ = measure.virial_sums(sim.pos, sim.pairs, fpair, lay.width)
    dy = np.diff(edges)
    assert (sl * dy).sum() * lay.width == pytest.approx(syy, rel=1e-12)
    assert (mp * dy).sum() * lay.width == pytest.approx(syy, rel=1e-12)
    # both estimate the same profile: interior slabs agree to within the per-particle noise
    inner = slice(1, len(sl) - 1)
    assert np.abs(sl[inner] - mp[inner]).mean() < 0.35 * mp[inner].mean()


def test_slab_average_of_the_method_of_planes_is_its_line_average(sheared_sim):
    sim = sheared_sim
    lay = sim.layout
    _, fpair = sim.contact_forces()
    edges = np.array([2.0, 5.0])
    _, mp = measure.slab_stress(sim.pos, sim.radii, sim.pairs, fpair, lay.width, edges)
    lines = np.linspace(2.0, 5.0, 20001)
    P = measure.method_of_planes(sim.pos, sim.pairs, fpair, lay.width, lines)
    assert mp[0] == pytest.approx(np.trapezoid(P, lines) / 3.0, rel=2e-3)


def test_slab_area_fractions_add_up_to_the_mean_area_fraction(sheared_sim):
    sim = sheared_sim
    lay = sim.layout
    edges = measure.slab_edges(sim.H)
    phi = measure.slab_area_fraction(sim.pos, sim.radii, lay.width, edges)
    mean = measure.area_fraction(sim.radii, lay.n_mobile, lay.width, sim.H)
    assert (phi * np.diff(edges)).sum() / sim.H == pytest.approx(mean, rel=1e-9)
    assert np.all((phi > 0.3) & (phi < 0.95))


def test_disk_area_in_a_strip_is_exact():
    pos = np.array([[0.0, 0.0]])
    radii = np.array([1.0])
    edges = np.array([-1.0, 0.0, 0.5, 1.0])
    phi = measure.slab_area_fraction(pos, radii, 10.0, edges)
    areas = phi * np.diff(edges) * 10.0
    cap = math.acos(0.5) - 0.5 * math.sqrt(0.75)  # circular segment above y = 0.5
    assert areas == pytest.approx([math.pi / 2, math.pi / 2 - cap, cap], rel=1e-12)
