"""The Lagrangian (particle-content) grid of the continuum engine.

The coordinate is ``z = int_0^y phi dy'`` (physics.md), so ``0 <= z <= Z`` with
``Z = phi_i H_i`` the particle content per unit wall length (length unit ``a``). The grid has
``N`` equal cells ``dz = Z/N`` and never moves: every cell holds the same particle content for
the whole run, so particle content is conserved exactly. The Eulerian picture follows from the
volume per particle content ``v = 1/phi``: cell ``i`` spans ``dy_i = v_i dz``, the height is
``H = sum_i v_i dz``.
"""

from __future__ import annotations

import attrs
import numpy as np


@attrs.frozen
class LagrangianGrid:
    """``cells`` equal cells on ``[0, Z]``.

    Parameters
    ----------
    Z : float
        Particle content ``phi_i H_i`` (length ``a``).
    cells : int
        Number of finite volumes ``N``.
    """

    Z: float
    cells: int

    @classmethod
    def from_layer(cls, phi_initial: float, height_over_a: float, cells: int) -> LagrangianGrid:
        """The grid of a uniform layer of height ``H_i/a`` at area fraction ``phi_i``."""
        return cls(float(phi_initial) * float(height_over_a), int(cells))

    @property
    def dz(self) -> float:
        """Cell width in particle content (length ``a``)."""
        return self.Z / self.cells

    @property
    def z_centres(self) -> np.ndarray:
        """Cell centres ``z_i = (i + 1/2) dz``."""
        return (np.arange(self.cells) + 0.5) * self.dz

    def height(self, v: np.ndarray) -> float:
        """Layer height ``H = sum_i v_i dz`` (length ``a``)."""
        return float(np.sum(v) * self.dz)

    def y_centres(self, v: np.ndarray) -> np.ndarray:
        """Cell-centre heights (length ``a``): ``y_i = dz (sum_{j<i} v_j + v_i/2)``."""
        dy = v * self.dz
        return np.cumsum(dy) - 0.5 * dy

    @staticmethod
    def bottom_value(P: np.ndarray) -> float:
        """``P(y = 0)`` at second order from the two lowest cells and ``dP/dz(0) = 0``:
        ``P(z) = a + b z^2`` through ``z = dz/2, 3dz/2`` gives ``(9 P_0 - P_1)/8``."""
        return float((9.0 * P[0] - P[1]) / 8.0)

    def depth_average(self, x: np.ndarray, v: np.ndarray) -> float:
        """Average over ``y`` of a cell quantity: ``sum_i x_i v_i / sum_i v_i``."""
        return float(np.dot(x, v) / np.sum(v))
