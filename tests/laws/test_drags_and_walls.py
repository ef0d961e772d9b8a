import math

import numpy as np
import pytest

from granflow.errors import SceneError
from granflow.laws.drags import Stokes, bidisperse_radii, stokes_resistance_of_mix
from granflow.laws.walls import FixedBottomWall, PressureTopWall


def test_mean_radius_is_the_mean_of_the_two_radii():
    a_s, a_l = bidisperse_radii(1.4)
    assert (a_s + a_l) / 2 == pytest.approx(1.0)
    assert a_l / a_s == pytest.approx(1.4)


def test_mix_resistance_equals_the_sum_of_particle_stokes_drags():
    # drag density of a mix with equal area fractions phi/2: sum_i 6 pi a_i n_i, n = phi/(2 pi a^2)
    a_s, a_l = bidisperse_radii(1.4)
    phi = 0.77
    density = sum(6 * math.pi * a * (phi / 2) / (math.pi * a**2) for a in (a_s, a_l))
    assert phi * stokes_resistance_of_mix(1.4) == pytest.approx(density)
    assert stokes_resistance_of_mix(1.4) == pytest.approx(6.1714, abs=1e-4)
    assert stokes_resistance_of_mix(1.0) == pytest.approx(6.0)  # the paper's R = 6


def test_auto_resistance_resolves_from_the_size_ratio():
    d = Stokes(resistance="auto").resolve(1.4)
    assert d.resistance(np.array([0.5]))[0] == pytest.approx(stokes_resistance_of_mix(1.4))


def test_particle_drag_is_stokes_on_translation_and_rotation():
    trans, rot = Stokes().particle_coefficients(np.array([1.0, 2.0]))
    assert np.allclose(trans, 6 * np.pi * np.array([1.0, 2.0]))
    assert np.allclose(rot, 8 * np.pi * np.array([1.0, 8.0]))


def test_auto_kappa_is_a_stokes_drag_per_wall_particle():
    # one touching layer of mean disks: N_wall a / l_x = 1/2, kappa = 3 pi
    assert PressureTopWall().resolve(0.5).kappa_value == pytest.approx(3 * math.pi)
    assert PressureTopWall(kappa=0).resolve(0.5).kappa_value == 0.0


def test_negative_kappa_is_refused_naming_the_key():
    with pytest.raises(SceneError, match=r"walls\.top\.kappa"):
        PressureTopWall.from_table({"kappa": -1.0}, "walls.top")


def test_wall_positions():
    assert PressureTopWall.position == "top"
    assert FixedBottomWall.position == "bottom"
