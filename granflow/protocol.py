"""The imposed viscous number after the step, ``J_ext(strain)``: steps, ramps, lists of both.

Strain is counted from the step (strain 0); before it the layer is in the steady state at
``J_initial``. A schedule is a list of :class:`Segment` s; each starts at its ``strain`` with
either a jump to ``J`` (``kind = "step"``) or a ramp, log-linear in ``J``, from the value
reached at its start to ``J`` at the next segment's start or at ``end`` (``kind = "ramp"``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import attrs
import numpy as np

from granflow.errors import SceneError


@attrs.frozen
class Segment:
    strain: float
    J: float
    kind: str = "step"  # "step" or "ramp"


@attrs.frozen
class Schedule:
    """``J_ext(strain)`` for ``strain >= 0``.

    Attributes
    ----------
    J_initial : float
        Viscous number of the steady state before the step (0: jammed start).
    segments : tuple of Segment
        Sorted by strain; the first starts at strain 0.
    """

    J_initial: float
    segments: tuple[Segment, ...]

    @classmethod
    def single_step(cls, J_initial: float, J_final: float) -> Schedule:
        return cls(J_initial, (Segment(0.0, J_final, "step"),))

    @classmethod
    def from_table(cls, J_initial: float, items: Sequence, key: str = "protocol.schedule"):
        """Build from the scene list ``[{strain = 0, J = 0.1}, {strain = 5, J = 0.01,
        kind = "ramp"}, ...]``. A ``step`` segment jumps to its ``J`` at its strain; a ``ramp``
        segment reaches its ``J`` at its strain, log-linearly from the previous segment's
        strain and value. The first segment must be a step at strain 0."""
        if not isinstance(items, (list, tuple)):
            raise SceneError(key, "a list of tables [{strain = ..., J = ...}, ...]", items)
        segs = []
        for n, item in enumerate(items):
            k = f"{key}[{n}]"
            if not isinstance(item, dict):
                raise SceneError(k, "a table {strain = ..., J = ..., kind = 'step'|'ramp'}", item)
            unknown = set(item) - {"strain", "J", "kind"}
            if unknown:
                from granflow.errors import UnknownKeyError

                raise UnknownKeyError(f"{k}.{sorted(unknown)[0]}", ["strain", "J", "kind"])
            s = item.get("strain")
            J = item.get("J")
            kind = item.get("kind", "step")
            if not _is_number(s) or s < 0:
                raise SceneError(f"{k}.strain", "a strain >= 0", s)
            if not _is_number(J) or not J > 0:
                raise SceneError(f"{k}.J", "a viscous number > 0", J)
            if kind not in ("step", "ramp"):
                raise SceneError(f"{k}.kind", "'step' or 'ramp'", kind)
            segs.append(Segment(float(s), float(J), kind))
        if not segs:
            raise SceneError(key, "a non-empty list of segments", items)
        strains = [g.strain for g in segs]
        if strains[0] != 0.0:
            raise SceneError(f"{key}[0].strain", "0 (the schedule starts at the step)", strains[0])
        if any(b <= a for a, b in itertools.pairwise(strains)):
            raise SceneError(key, "segments in increasing strain", strains)
        if segs[0].kind == "ramp":
            raise SceneError(f"{key}[0].kind", "'step' (a ramp needs a segment before it)", "ramp")
        return cls(float(J_initial), tuple(segs))

    @property
    def J_final(self) -> float:
        return self.segments[-1].J

    def __call__(self, strain: float) -> float:
        """``J_ext`` at ``strain`` (right-continuous at steps)."""
        segs = self.segments
        if strain < 0:
            return self.J_initial
        i = int(np.searchsorted([g.strain for g in segs], strain, side="right")) - 1
        g = segs[i]
        if i + 1 < len(segs) and segs[i + 1].kind == "ramp":
            return _loglin(g.J, segs[i + 1].J, g.strain, segs[i + 1].strain, strain)
        return g.J

    def jumps(self) -> tuple[float, ...]:
        """Strains > 0 where ``J_ext`` jumps (the solver lands on them and re-initialises)."""
        return tuple(
            g.strain
            for i, g in enumerate(self.segments)
            if i > 0 and g.kind == "step" and g.J != self(math.nextafter(g.strain, -1.0))
        )

    def kinks(self) -> tuple[float, ...]:
        """Strains where ``J_ext`` is continuous but not smooth (starts and ends of ramps)."""
        out = []
        for i, g in enumerate(self.segments):
            if g.kind == "ramp":
                out.append(self.segments[i - 1].strain)
                out.append(g.strain)
        return tuple(sorted(set(s for s in out if s > 0)))

    def to_table(self) -> list[dict]:
        return [{"strain": g.strain, "J": g.J, "kind": g.kind} for g in self.segments]


def _loglin(J0, J1, s0, s1, s):
    t = min(max((s - s0) / (s1 - s0), 0.0), 1.0)
    return math.exp((1 - t) * math.log(J0) + t * math.log(J1))


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
