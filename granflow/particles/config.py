"""The particle engine's scene sections: ``[particles]`` (the system) and ``[engine]`` (numerics).

Lengths are in units of ``a``, the arithmetic mean of the two radii (``a_s = 2/(1 + ratio)``,
``a_l = ratio * a_s``); times in ``1/gammadot`` (strain); forces in ``eta_f gammadot a`` per unit
depth of the monolayer, so that a 2D pressure (force per length) is in ``eta_f gammadot`` and
the imposed pressure is ``P_ext = 1/J_ext``.
"""

from __future__ import annotations

import math

import attrs

from granflow.errors import SceneError
from granflow.laws.base import Law, auto_or, non_negative, positive, unit_interval


def _integer_at_least(lo: int):
    def check(inst, attribute, value):
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            raise ValueError(f"an integer >= {lo}|{value!r}")

    return check


def _optional_positive(inst, attribute, value):
    if value is not None:
        positive(inst, attribute, value)


#: memory of one mobile particle: its state (positions, velocities, forces, the Heun stages),
#: about 15 listed pairs with their springs and gaps, and their blocks of the resistance matrix
#: and its factor (a low estimate: only counts that cannot fit are refused)
BYTES_PER_PARTICLE = 4096


def _count(inst, attribute, value):
    _integer_at_least(MIN_COUNT)(inst, attribute, value)
    from granflow.scene import format_bytes, memory_bytes

    need, limit = value * BYTES_PER_PARTICLE, memory_bytes()
    if need > limit:
        raise ValueError(
            f"a particle count whose arrays fit in memory (about {BYTES_PER_PARTICLE} bytes per "
            f"particle with its neighbour and resistance structures: {format_bytes(need)}, more "
            f"than the {format_bytes(limit)} of this machine)|{value!r}"
        )


def _at_most(hi: float):
    """attrs validator: a finite number in ``(0, hi]``."""

    def check(inst, attribute, value):
        positive(inst, attribute, value)
        if value > hi:
            raise ValueError(f"a number in (0, {hi:g}]|{value!r}")

    return check


_stiffness = auto_or(positive, "a finite spring constant > 0 (units eta_f gammadot)")


def _spec_list(value):
    return list(value) if isinstance(value, tuple) else value


def _start_from(inst, attribute, value):
    if isinstance(value, str):
        return
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, str) and v for v in value):
        return
    raise ValueError(
        f'a state spec "RUN.zarr[:STRAIN]" or a list of them, one per realisation|{value!r}'
    )


def _lubrication(inst, attribute, value):
    if not isinstance(value, bool):
        raise ValueError(f"true or false|{value!r}")


def _contact_damping(inst, attribute, value):
    from granflow.particles.lubrication import CONTACT_DAMPINGS

    if value not in CONTACT_DAMPINGS:
        raise ValueError(f'one of "lubrication", "relaxation_time"|{value!r}')


def _relaxation_time(inst, attribute, value):
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or not value > 0
    ):
        raise ValueError(
            f"a finite contact relaxation time > 0 (strain units, 1/gammadot)|{value!r}"
        )


#: the ``--quick`` size of the particle scenes (see :meth:`ParticleSection.quick_overrides`)
QUICK = {"count": 150, "width_over_a": 20.0, "preshear_strain": 2.0, "strain": 2.0}

#: smallest mobile-particle count and box width accepted
MIN_COUNT = 10
MIN_WIDTH = 10.0


@attrs.frozen
class ParticleSection(Law):
    """The ``[particles]`` table: the simulated layer.

    Parameters
    ----------
    count : int
        Number of mobile disks ``N`` (>= 10).
    width_over_a : float or None
        Box width ``l_x / a`` (periodic in x). Default 66 (with N = 600 this gives the paper's
        ``H/a`` about 33 at ``J = 1e-4``) unless ``aspect_ratio`` is given.
    aspect_ratio : float or None
        ``l_x / H_c`` with ``H_c`` the layer height at the jamming fraction ``phi_c``; an
        alternative to ``width_over_a``.
    large_area_share : float
        Share of the mobile area fraction held by the large disks (0.5: equal area fractions,
        about 1.96 small disks per large one at ratio 1.4).
    preshear_strain : float
        Strain of pre-shear at ``J_initial`` before the step (default 20).
    seed : int
        Seed of the random insertion (member ``m`` of a realisation set uses ``seed + m``).
    realizations : int
        Independent members (seeds ``seed, seed + 1, ...``).
    friction : float
        Coulomb coefficient ``mu_p`` of the contacts (0 turns the tangential springs off).
    stiffness : float or "auto"
        Normal spring constant ``k_n`` (units ``eta_f gammadot``, i.e. force per overlap);
        ``"auto"`` keeps the largest overlap below 2 % of the pair's mean diameter and retunes
        itself during the run. ``k_t = k_n / 2``.
    lubrication : bool
        Pairwise regularised lubrication (:mod:`granflow.particles.stepper_lubricated`;
        the ``particles-*`` scenes set it; ``engine.skin = "auto"`` then lists every pair
        within the lubrication cut-off). False: the drag-only fast path.
    contact_damping : {"lubrication", "relaxation_time"}
        The dashpot of a contact (lubrication on; the drag-only path has none).
        ``"lubrication"`` (the default): the lubrication frozen at zero gap, squeeze ``~ 1/delta``
        and shear/rotation ``~ ln(1/delta)``; its normal relaxation time ``X_0/k_n``
        (``X_0 = 3900-5500 eta_f a``) is 0.01 strain at ``k_n = 5e5``, the auto stiffness near
        ``J = 1e-3``. ``"relaxation_time"``: LF_DEM's (Mari et al. 2014)
        normal dashpot, the squeeze function replaced in contact by ``L_c = 4 k_n t_r / (6 pi)``
        (a pair of radius ``a`` relaxes its overlap in ``a t_r``, ``t_r`` =
        ``contact_relaxation_time``; it follows the auto stiffness), the shear and rotation
        terms frozen at contact as with ``"lubrication"`` (:mod:`granflow.particles.lubrication`).
    contact_relaxation_time : float
        ``t_r`` of ``contact_damping = "relaxation_time"`` in strain units (``1/gammadot``), > 0;
        default 1e-3, LF_DEM's. Not used with ``"lubrication"``.
    lubrication_shift : bool
        True (the default): the gap functions are shifted to vanish at the cut-off ``xi_c = 0.5``
        (``1/(xi+delta) - 1/(xi_c+delta)``, ``ln((xi_c+delta)/(xi+delta))``: no force jumps at
        the cut-off). False: the unshifted forms of Mari et al. 2014 and LF_DEM, cut abruptly
        at ``xi_c``.
    displacement_limit : float
        Largest non-affine displacement of a particle per time step, in ``a``.
    max_overlap : float
        Overlap bound of the ``"auto"`` stiffness, as a fraction of the pair's mean diameter.
    start_from : str or list of str
        Branch from kept states of other runs instead of preparing a layer
        (:mod:`granflow.states`, CLI ``--from``): ``"RUN.zarr"`` (the state at the step),
        ``"RUN.zarr:STRAIN"`` (strain relative to the step, negative in the pre-shear); for a
        source with realisations member ``k`` takes the source's member ``k``; a list gives
        one spec per realisation. The branch pre-shears for ``preshear_strain`` at
        ``J_initial`` from the state (0: the step at once) with this scene's contact model,
        stiffness and numerics. ``""`` (default): a new layer.
    keep_states_every : float
        Keep a restart state every this many strain of the pre-shear, counted back from the
        step (0, the default: only at the end of the preparation and at the step): states of
        one long pre-shear, several correlation times apart, to branch realisations from.
    """

    name = "particles"

    count: int = attrs.field(default=600, validator=_count)
    width_over_a: float | None = attrs.field(default=None, validator=_optional_positive)
    aspect_ratio: float | None = attrs.field(default=None, validator=_optional_positive)
    large_area_share: float = attrs.field(default=0.5, validator=unit_interval)
    preshear_strain: float = attrs.field(default=20.0, validator=non_negative)
    seed: int = attrs.field(default=1, validator=_integer_at_least(0))
    realizations: int = attrs.field(default=1, validator=_integer_at_least(1))
    friction: float = attrs.field(default=0.5, validator=non_negative)
    stiffness: float | str = attrs.field(default="auto", validator=_stiffness)
    lubrication: bool = attrs.field(default=False, validator=_lubrication)
    contact_damping: str = attrs.field(default="lubrication", validator=_contact_damping)
    contact_relaxation_time: float = attrs.field(default=1e-3, validator=_relaxation_time)
    lubrication_shift: bool = attrs.field(default=True, validator=_lubrication)
    displacement_limit: float = attrs.field(default=1e-3, validator=positive)
    max_overlap: float = attrs.field(default=0.02, validator=unit_interval)
    start_from: str | list = attrs.field(default="", validator=_start_from, converter=_spec_list)
    keep_states_every: float = attrs.field(default=0.0, validator=non_negative)

    def start_specs(self) -> list[str]:
        """One state spec per realisation (empty: no branch). A single spec for several
        realisations names a source with realisations: member ``k`` of it for member ``k``."""
        if not self.start_from:
            return []
        if isinstance(self.start_from, str):
            return [self.start_from] * self.realizations
        return list(self.start_from)

    def validate(self):
        if self.width_over_a is not None and self.aspect_ratio is not None:
            raise SceneError("aspect_ratio", "either width_over_a or aspect_ratio", "both")
        if self.width_over_a is not None and self.width_over_a < MIN_WIDTH:
            raise SceneError(
                "width_over_a",
                f"a box width l_x/a >= {MIN_WIDTH:g} (the frozen-particle walls and the "
                "periodic cell list need at least a few diameters)",
                self.width_over_a,
            )
        if self.displacement_limit > 0.05:
            raise SceneError(
                "displacement_limit", "a displacement per step <= 0.05 a", self.displacement_limit
            )
        if self.max_overlap > 0.1:
            raise SceneError("max_overlap", "an overlap bound <= 0.1", self.max_overlap)
        if isinstance(self.start_from, list) and len(self.start_from) != self.realizations:
            raise SceneError(
                "start_from",
                f"one state spec per realisation ({self.realizations}, particles.realizations)",
                self.start_from,
            )

    def box_width(self, radii: tuple[float, float], phi_c: float) -> float:
        """``l_x / a`` from ``width_over_a`` or ``aspect_ratio``."""
        if self.width_over_a is not None:
            return float(self.width_over_a)
        if self.aspect_ratio is None:
            return 66.0
        area = self.count * math.pi * mean_square_radius(radii, self.large_area_share)
        # l_x H_c phi_c = area and l_x = ratio * H_c
        return math.sqrt(self.aspect_ratio * area / phi_c)

    @staticmethod
    def quick_overrides() -> dict[str, float]:
        """``--set`` overrides giving the ``--quick`` size (a small layer, short strains)."""
        return {
            "particles.count": QUICK["count"],
            "particles.width_over_a": QUICK["width_over_a"],
            "particles.preshear_strain": QUICK["preshear_strain"],
            "protocol.strain": QUICK["strain"],
        }


def species_fractions(radii: tuple[float, float], large_area_share: float) -> float:
    """Number fraction of large disks for the given area share of the large disks."""
    a_s, a_l = radii
    # n_l a_l^2 / (n_s a_s^2 + n_l a_l^2) = share
    w_l = large_area_share / a_l**2
    w_s = (1.0 - large_area_share) / a_s**2
    return w_l / (w_l + w_s)


def mean_square_radius(radii: tuple[float, float], large_area_share: float) -> float:
    """``<a_i^2>`` over the mobile disks (units ``a^2``)."""
    x_l = species_fractions(radii, large_area_share)
    return (1 - x_l) * radii[0] ** 2 + x_l * radii[1] ** 2


_skin = auto_or(_at_most(2.0), "a neighbour-list skin in (0, 2] a")


#: "auto" skin: the margin of the pair list beyond the reach of the interactions (contacts
#: 2 a_max; with lubrication 1.25 (a_i + a_j), i.e. ``GAP_CUTOFF a_max`` more)
SKIN_MARGIN = 0.4
#: smallest margin beyond the lubrication reach accepted for a user's skin (below it the list
#: is rebuilt every few steps)
MIN_LUBRICATION_MARGIN = 0.05


#: "auto" contact_time_fraction with drag only and with lubrication
DRAG_CONTACT_FRACTION = 0.25
LUBRICATED_CONTACT_FRACTION = 0.8
#: largest contact_time_fraction accepted with implicit springs (above 1: only for them)
IMPLICIT_MAX_FRACTION = 20.0


_fraction = auto_or(positive, "a fraction in (0, 1]")


def _wall_seconds(value) -> float:
    if isinstance(value, str):
        from granflow import units

        q = units.parse_quantity("engine.checkpoint_wall", value, "[time]")
        return float(q.to("s").magnitude)
    return float(value)


def _wall_time(inst, attribute, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ValueError(f'a wall time in seconds or with units ("10 min")|{value!r}')
    try:
        seconds = _wall_seconds(value)
    except SceneError as exc:
        raise ValueError(f'a wall time in seconds or with units ("10 min")|{value!r}') from exc
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f'a wall time > 0 (seconds, or "10 min")|{value!r}')


#: values of ``engine.springs``
SPRING_SCHEMES = ("auto", "implicit", "explicit")


def _springs(inst, attribute, value):
    if value not in SPRING_SCHEMES:
        raise ValueError(f'one of "auto", "implicit", "explicit"|{value!r}')


def _snapshot_every(inst, attribute, value):
    if value == "none":
        return
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or not value > 0
    ):
        raise ValueError(f'a strain > 0 between particle snapshots, or "none"|{value!r}')


def lubrication_skin(a_max: float, margin: float) -> float:
    """Skin that lists every pair within the lubrication cut-off plus ``margin`` (units a)."""
    from granflow.particles.lubrication import GAP_CUTOFF

    return GAP_CUTOFF * a_max + margin


@attrs.frozen
class ParticleOptions(Law):
    """Numerical options of the particle engine (``[engine]`` minus ``solver``).

    Parameters
    ----------
    skin : float or "auto"
        Verlet-list skin in ``a``: pairs are listed up to a centre distance ``2 a_max + skin``.
        ``"auto"`` (the default): 0.4 with drag only; with lubrication the list must also hold
        every pair within the lubrication cut-off ``1.25 (a_i + a_j)`` and keep a margin for
        the motion between rebuilds, so ``GAP_CUTOFF a_max + 0.4`` (0.98 at size ratio 1.4).
        A number smaller than ``GAP_CUTOFF a_max + 0.05`` with lubrication is refused.
    checkpoint_every : float
        Strain between checkpoints (pre-shear included): a checkpoint is taken at the first
        return of the time-step kernel past each multiple (never a kernel goal), and always at
        the end of the preparation and at the step. A checkpoint changes nothing in the
        trajectory (the lubricated solve's warm state is kept with it), so runs with and
        without resume, and with any checkpoint interval, are bit-for-bit equal.
    checkpoint_wall : float or str
        Longest wall time between two checkpoints (seconds, or a time such as ``"10 min"``;
        default 10 min): the habit of cluster users facing preemption.
    workers : int
        Threads running realisation members at once (the time-step kernel releases the GIL).
    contact_time_fraction : float or "auto"
        Time step bound as a fraction of the contact time ``t_c``, the Heun stability limit
        of the stiffest isolated contact: ``c_min / k_n`` with drag only (a packing's
        multi-contact modes relax up to 3 times faster: ``"auto"`` is 0.25), with lubrication
        ``2 / (k_n max mu_c)`` (:func:`granflow.particles.stepper_lubricated.
        contact_relaxation_rate`, a proven bound for every linearised mode of the packing;
        the Heun step is stable for fractions below 1: ``"auto"`` is 0.8, its steps and
        accuracy against smaller fractions in ``benchmarks/README.md``). With implicit
        springs (below)
        the tangential springs do not bound the step and ``t_c`` is that of the normal spring
        against its dashpot, ``2 / (k_n mu_n)`` (``"auto"``: 0.8; fractions above 1 are
        allowed with ``springs = "implicit"`` only, up to 20: the implicit step is stable
        beyond 1, at a cost in accuracy, see ``benchmarks/implicit_springs.py``; an explicit
        step never takes more than 1).
    springs : {"auto", "implicit", "explicit"}
        How the lubricated kernel integrates the contact springs. ``"implicit"``: in the
        velocity solve, by the linearly implicit Rosenbrock method ROS2
        (:mod:`granflow.particles.stepper_implicit`; L-stable, second order), so that the stiff
        tangential springs do not bound the step. ``"explicit"``: the Heun step of
        :mod:`granflow.particles.stepper_lubricated`. ``"auto"``: implicit where the explicit
        contact-time bound falls below 1/16 of the displacement limit's cap on the affine
        approach, ``displacement_limit / (gammadot 2 a_max)`` (stiff springs at low J: there
        the implicit step, 1.7-3.6 times as costly, is at least 3 times longer), else explicit;
        re-decided whenever the auto stiffness changes ``k_n``; frictionless scenes are explicit
        under "auto" (their normal springs are slow against the dashpots). The drag-only kernel
        is always explicit (its springs relax against the drag alone, its solve is diagonal).
    snapshot_every : float or "none"
        Strain between particle snapshots after the step (``snapshots/`` of the run store:
        positions, radii, velocities, per-particle contact and lubrication forces; 0, every,
        2 every, ...). ``"none"`` (the default): snapshots at ``protocol.record_profiles_at``
        and at the end only, which are events of the run anyway, so the trajectory is the
        same with and without snapshots; an interval adds its strains as kernel goals (a step
        cut short to land on each: the trajectory then differs at round-off).
    """

    name = "particles"

    skin: float | str = attrs.field(default="auto", validator=_skin)
    checkpoint_every: float = attrs.field(default=5.0, validator=positive)
    checkpoint_wall: float | str = attrs.field(default="10 min", validator=_wall_time)
    workers: int = attrs.field(default=1, validator=_integer_at_least(1))
    contact_time_fraction: float | str = attrs.field(default="auto", validator=_fraction)
    springs: str = attrs.field(default="auto", validator=_springs)
    snapshot_every: float | str = attrs.field(default="none", validator=_snapshot_every)

    @property
    def checkpoint_wall_seconds(self) -> float:
        """``checkpoint_wall`` in seconds."""
        return _wall_seconds(self.checkpoint_wall)

    def implicit_springs(self, lubricated: bool) -> bool:
        """Whether the lubricated kernel may integrate the springs implicitly."""
        return lubricated and self.springs != "explicit"

    def resolved(self, lubrication: bool, a_max: float) -> ParticleOptions:
        """These options with ``skin = "auto"`` replaced by its value (see ``skin``)."""
        if self.skin != "auto":
            return self
        skin = lubrication_skin(a_max, SKIN_MARGIN) if lubrication else SKIN_MARGIN
        return attrs.evolve(self, skin=skin)

    def contact_fraction(self, lubricated: bool, implicit: bool = False) -> float:
        """``contact_time_fraction`` for the drag-only or the lubricated kernel; an explicit
        step (drag-only, the preparation, explicit springs) never takes more than 1 (its
        stability limit), whatever was asked for the implicit one."""
        if self.contact_time_fraction != "auto":
            f = float(self.contact_time_fraction)
            return f if implicit else min(f, 1.0)
        return LUBRICATED_CONTACT_FRACTION if lubricated else DRAG_CONTACT_FRACTION

    def validate(self):
        f = self.contact_time_fraction
        if f != "auto" and f > IMPLICIT_MAX_FRACTION:
            raise SceneError(
                "contact_time_fraction",
                f"a fraction <= 1 of the contact relaxation time (<= {IMPLICIT_MAX_FRACTION:g} "
                "with implicit springs)",
                f,
            )
