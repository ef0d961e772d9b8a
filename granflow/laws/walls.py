"""Walls: boundary conditions of the continuum engine and the walls of the particle engine.

Continuum engine (units of :mod:`granflow.units`): the bottom wall is impermeable,
``d_y P(0) = 0``; the top wall carries the imposed pressure and moves with the particles, with
the force balance ``P(H) + kappa/(phi R) d_y P(H) = 1/J_ext`` (``kappa`` the hydraulic
resistance of the permeable top wall, 0 allowed). That ``kappa`` is the one thing the
continuum engine asks of a top wall: :meth:`Wall.hydraulic_resistance`, which a top-wall law
must implement (the base class raises a :class:`~granflow.errors.SceneError` naming the law).
"""

from __future__ import annotations

import abc
import math
from typing import ClassVar

import attrs

from granflow.errors import SceneError
from granflow.laws.base import Law, auto_or, non_negative


@attrs.frozen
class Wall(Law, abc.ABC):
    """A wall law; ``position`` is ``"top"`` or ``"bottom"`` (where it may be used)."""

    position: ClassVar[str] = ""

    def resolve(self, wall_particles_per_length: float) -> Wall:
        """Replace ``"auto"`` parameters; ``wall_particles_per_length`` is ``N_wall a / l_x``."""
        return self

    # ---- continuum side ------------------------------------------------------------------

    def hydraulic_resistance(self, wall_particles_per_length: float) -> float:
        """``kappa/eta_f`` of the wall in the continuum top-wall balance
        ``P(H) + kappa/(phi R) d_y P(H) = 1/J_ext`` (dimensionless, >= 0), with any ``"auto"``
        resolved for ``wall_particles_per_length = N_wall a / l_x``.

        The continuum engine's contract for a top wall: a law used as ``[walls.top]`` must
        override this. The base raises :class:`SceneError` naming the law.
        """
        raise SceneError(
            "walls.top.law",
            "a top wall that gives the hydraulic resistance kappa the continuum engine needs "
            "(Wall.hydraulic_resistance)",
            self.name or type(self).__name__,
            f"{type(self).__module__}.{type(self).__qualname__} does not implement it",
        )

    # ---- particle side -------------------------------------------------------------------

    #: gap between neighbouring frozen wall disks, as a fraction of their mean diameter
    wall_gap: ClassVar[float] = 0.02

    def frozen_disks(self, width: float, radii: tuple[float, float], rng):
        """The particle engine's wall: a rough row of frozen disks along ``[0, width)``.

        Equal numbers of small and large disks (``radii`` in units of ``a``) in random order
        (from the numpy Generator ``rng``), evenly spaced with a gap of about
        ``wall_gap`` mean diameters, too narrow for any mobile disk. Returns ``(x, r)``.
        """
        import numpy as np

        mean_d = radii[0] + radii[1]
        n = int(width // (mean_d * (1 + self.wall_gap)))
        if n < 3:
            raise SceneError("particles.width_over_a", "a box wide enough for 3 wall disks", width)
        r = np.where(np.arange(n) % 2 == 0, radii[0], radii[1])
        rng.shuffle(r)
        gap = (width - 2 * r.sum()) / n
        x = np.empty(n)
        pos = 0.0
        for k in range(n):
            x[k] = pos + r[k]
            pos += 2 * r[k] + gap
        return x, r

    def particle_kappa(self, wall_particles_per_length: float) -> float:
        """Hydraulic resistance ``kappa/eta_f`` of the wall as a rigid body in the particle
        engine (units ``eta_f``; the wall's drag per length is ``kappa (u_wall - u_inf)``).
        A wall without one (fixed walls) returns 0."""
        return 0.0


@attrs.frozen
class FixedBottomWall(Wall):
    """Fixed, impermeable bottom wall (no particle or fluid flux: ``u(0) = 0``)."""

    name = "fixed"
    position = "bottom"


_kappa_value = auto_or(non_negative, "a number >= 0")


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

    def particle_kappa(self, wall_particles_per_length):
        """``kappa`` with ``"auto"`` resolved: ``6 pi N_wall a / l_x``, a Stokes drag on
        each wall disk (``wall_particles_per_length`` is ``sum_wall a_k / l_x``)."""
        return self.resolve(wall_particles_per_length).kappa_value

    def hydraulic_resistance(self, wall_particles_per_length):
        """``kappa`` with ``"auto"`` resolved (the same value as :meth:`particle_kappa`)."""
        return self.resolve(wall_particles_per_length).kappa_value

    @property
    def kappa_value(self) -> float:
        if self.kappa == "auto":
            raise SceneError("walls.top.kappa", "a resolved value (call resolve first)", "auto")
        return float(self.kappa)
