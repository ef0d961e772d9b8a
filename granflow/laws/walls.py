"""Walls: boundary conditions of the continuum engine and the walls of the particle engine.

Continuum engine (units of :mod:`granflow.units`): the bottom wall is impermeable,
``d_y P(0) = 0``; the top wall carries the imposed pressure and moves with the particles, with
the force balance ``P(H) + kappa/(phi R) d_y P(H) = 1/J_ext`` (``kappa`` the hydraulic
resistance of the permeable top wall, 0 allowed).
"""

from __future__ import annotations

import abc
import math
from typing import ClassVar

import attrs

from granflow.errors import SceneError
from granflow.laws.base import Law


@attrs.frozen
class Wall(Law, abc.ABC):
    """A wall law; ``position`` is ``"top"`` or ``"bottom"`` (where it may be used)."""

    position: ClassVar[str] = ""

    def resolve(self, wall_particles_per_length: float) -> Wall:
        """Replace ``"auto"`` parameters; ``wall_particles_per_length`` is ``N_wall a / l_x``."""
        return self


@attrs.frozen
class FixedBottomWall(Wall):
    """Fixed, impermeable bottom wall (no particle or fluid flux: ``u(0) = 0``)."""

    name = "fixed"
    position = "bottom"


def _kappa_value(inst, attribute, value):
    if value == "auto":
        return
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value >= 0)
    ):
        raise ValueError(f'a number >= 0 or "auto"|{value!r}')


@attrs.frozen
class PressureTopWall(Wall):
    """Pressure-loaded, fluid-permeable top wall, free to move vertically.

    Parameters
    ----------
    kappa : float or "auto"
        Hydraulic resistance over the fluid viscosity, ``kappa/eta_f`` (dimensionless);
        ``"auto"`` is a Stokes drag on each wall particle, ``6 pi N_wall a / l_x``
        (``3 pi`` for one touching layer of mean-size disks).
    """

    name = "pressure"
    position = "top"

    kappa: float | str = attrs.field(default="auto", validator=_kappa_value)

    def resolve(self, wall_particles_per_length):
        if self.kappa == "auto":
            return attrs.evolve(self, kappa=6.0 * math.pi * wall_particles_per_length)
        return self

    @property
    def kappa_value(self) -> float:
        if self.kappa == "auto":
            raise SceneError("walls.top.kappa", "a resolved value (call resolve first)", "auto")
        return float(self.kappa)
