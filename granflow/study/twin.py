"""The continuum twin of a run: the one place that says which continuum scene a run is.

:func:`continuum_scene` builds, from a run store (particle or continuum), the continuum scene
that describes the same experiment: the run's suspension, rheology, closure, drag, bottom
wall and protocol (its J schedule, strain and record grid: the twin records at the same
strains), and, for a particle run, the layer height and the top wall's hydraulic resistance
the particles actually had just before the step. ``granflow calibrate gamma0`` runs it at
trial closure parameters; ``granflow compare`` runs it beside the run.

What a particle run gives its twin (:func:`twin_inputs`):

- ``H_i``: the top wall's height in the kept restart state at the step (``states/0/``,
  :func:`granflow.states.read_state` and :func:`granflow.particles.measure.state_summary`);
  for a realisations store the mean over the members that kept one. A store without any kept
  state falls back to the ``H_over_a`` record at strain 0 (the first record after the step:
  the wall has not moved yet, to the stiffness' round-off).
- ``kappa``: the top wall's resistance as the particle engine applied it (``"auto"`` is
  ``6 pi sum_wall a_k / l_x`` of the run's own wall disks, not the continuum engine's
  ``3 pi``), from the same state; without a state, from the scene's wall law and the wall the
  particle engine builds for the scene's box (the same disks, whatever their order).
- ``phi_i``: **not** taken from the particles. The continuum engine starts from the steady
  state at ``J_initial`` of its rheology, ``phi_i = phi_SS(J_i)``, uniform; the twin keeps
  the particles' ``H_i``, so its particle content is ``Z = phi_SS(J_i) H_i``. The particles'
  own fraction at the step (:attr:`TwinInputs.phi_particle`: ``state_summary``'s ``phi``,
  the mobile disks plus the halves of the wall disks inside ``[0, H]`` over ``l_x H``, the
  same convention as the ``phi_mean`` series) is reported beside it, so that a mismatch of the
  rheology shows: calibrate the rheology first (``granflow calibrate steady``) and give it as
  ``rheology=`` to make the two agree. The wall disks' halves make ``phi_particle`` differ from
  a bulk fraction by a wall layer of about ``a/H``: the steady calibration takes the bulk
  fraction from the central part of the profiles for that reason.

A continuum run's twin is its own scene (with the closure, rheology and overrides given).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from granflow.errors import GranflowError
from granflow.laws.base import Law
from granflow.runs.store import Run, open_run
from granflow.scene import Scene, load_scene
from granflow.scenetable import read_scene_table

#: the built-in scene whose ``[engine]`` section a particle run's twin takes
BASE_SCENE = "dilation"


@attrs.frozen
class TwinInputs:
    """What the twin of a run takes from the run itself.

    Attributes
    ----------
    engine : str
        ``"particles"`` or ``"continuum"``.
    H_i : float
        Layer height before the step, ``H_i / a``.
    kappa : float or None
        The top wall's resistance the run had (``kappa / eta_f``); None for a continuum run
        (its scene's own wall law is kept).
    phi_particle : float or None
        The particles' area fraction at the step (walls' halves counted, see the module
        docstring); None for a continuum run or without a kept state.
    source : str
        Where ``H_i`` and ``kappa`` came from (``"states/0 of 3 members"``,
        ``"H_over_a at strain 0 (no kept state)"``, ``"scene"``).
    members : int
        Realisations averaged (0 for a single run or a continuum run).
    """

    engine: str
    H_i: float
    kappa: float | None
    phi_particle: float | None
    source: str
    members: int = 0


def as_run(run) -> Run:
    """A :class:`~granflow.runs.store.Run` from a run or a store path."""
    if isinstance(run, Run):
        return run
    if isinstance(run, (str, Path)):
        return open_run(run)
    raise GranflowError(f"expected a run store path or a granflow Run, got {type(run).__name__}")


def run_name(run: Run) -> str:
    """How messages and tables name a run: its path, or ``<memory>``."""
    return str(run.path) if run.path is not None else "<memory>"


def is_particle_run(run: Run) -> bool:
    """Whether ``run`` was made by the particle engine (its scene has a ``[particles]``
    section, or its solver says so)."""
    return bool(run.scene.get("particles")) or run.solver == "particles"


def _particle_scene(run: Run) -> Scene:
    try:
        return load_scene(run.scene, source_name=run_name(run))
    except GranflowError as exc:
        raise GranflowError(
            f"run {run_name(run)!r}: its stored scene cannot be loaded again: {exc}"
        ) from None


def _member_sources(run: Run) -> list[str]:
    """The store paths whose ``states/0`` to read: every member's, or the run's own."""
    if run.path is None:
        return []
    members = [m for m in run.members if m.path is not None]
    if members:
        return [str(m.path) for m in members]
    return [str(run.path)]


def _scene_kappa(scene: Scene) -> float:
    """The top wall's resistance the particle engine builds for ``scene``'s box: its own
    wall disks (equal numbers of both sizes, so their radius sum does not depend on the
    seed's order)."""
    radii = scene.suspension.radii
    width = scene.particles.box_width(radii, scene.rheology.phi_c)
    _, r = scene.walls.top.frozen_disks(width, radii, np.random.default_rng(0))
    return float(scene.walls.top.particle_kappa(float(np.sum(r)) / width))


def twin_inputs(run) -> TwinInputs:
    """``H_i``, ``kappa`` and the particles' ``phi`` at the step of ``run`` (see the module
    docstring for where each comes from)."""
    run = as_run(run)
    if not is_particle_run(run):
        layer = run.scene.get("layer") or {}
        H = layer.get("height_over_a") if isinstance(layer, Mapping) else None
        if not isinstance(H, (int, float)) or isinstance(H, bool):
            raise GranflowError(
                f"run {run_name(run)!r}: expected a continuum scene with layer.height_over_a "
                f"or a particle scene, got a scene without either"
            )
        return TwinInputs("continuum", float(H), None, None, "scene")

    from granflow import states
    from granflow.particles.measure import state_summary

    scene = _particle_scene(run)
    summaries = []
    for path in _member_sources(run):
        try:
            state, _ = states.read_state(f"{path}:0")
        except states.StateError:
            continue
        summaries.append(state_summary(state, scene))
    n_members = len(run.members)
    if summaries:
        H_i = float(np.mean([s["H_over_a"] for s in summaries]))
        kappa = float(np.mean([s["kappa"] for s in summaries]))
        phi = float(np.mean([s["phi"] for s in summaries]))
        if n_members:
            source = f"states/0 of {len(summaries)} of {n_members} members"
        else:
            source = "states/0"
        return TwinInputs("particles", H_i, kappa, phi, source, n_members)
    H_i = run.at_strain("H_over_a", 0.0)
    if not math.isfinite(H_i):
        raise GranflowError(
            f"run {run_name(run)!r}: expected a kept state at the step (states/0) or an "
            "H_over_a record at strain 0, found neither"
        )
    return TwinInputs(
        "particles",
        float(H_i),
        _scene_kappa(scene),
        None,
        "H_over_a at strain 0 (no kept state)",
        n_members,
    )


def _law_table(law, what: str) -> dict[str, Any]:
    if isinstance(law, Law):
        return law.to_table()
    if isinstance(law, Mapping):
        return dict(law)
    raise GranflowError(
        f"{what}: expected a law or its scene table such as {{law = '...'}}, "
        f"got {type(law).__name__}"
    )


def continuum_scene(
    run,
    *,
    closure=None,
    rheology=None,
    overrides: Mapping[str, Any] | Sequence[str] = (),
    inputs: TwinInputs | None = None,
) -> Scene:
    """The continuum scene of ``run`` (a run store path or a :class:`Run`).

    ``engine.solver = "continuum"``; for a particle run the ``[engine]`` section is the
    built-in ``dilation`` scene's and ``[layer]`` is ``H_i``, the top wall's ``kappa`` the
    one the particles had (:func:`twin_inputs`); everything else (suspension, rheology,
    closure, drag, bottom wall, protocol) is the run's own. The continuum starts at
    ``phi_SS(J_i)`` of the rheology, not at the particles' fraction (module docstring).

    Parameters
    ----------
    closure, rheology : law or mapping, optional
        Replace the run's closure or rheology (a law instance or its scene table).
    overrides : mapping or sequence of ``"section.key=value"``
        Applied last, as :func:`granflow.load_scene` does (e.g. ``engine.cells=50``).
    inputs : TwinInputs, optional
        :func:`twin_inputs` of ``run`` if already computed.
    """
    run = as_run(run)
    if inputs is None:
        inputs = twin_inputs(run)
    stored = dict(run.scene)
    if inputs.engine == "continuum":
        raw = {k: v for k, v in stored.items() if k != "derived"}
    else:
        base, _ = read_scene_table(BASE_SCENE)
        walls = dict(stored.get("walls") or {})
        top = dict(walls.get("top") or {"law": "pressure"})
        top["kappa"] = float(inputs.kappa)
        walls["top"] = top
        raw = {
            "title": f"continuum twin of {run_name(run)}",
            "dimension": stored.get("dimension", 2),
            "suspension": stored.get("suspension"),
            "rheology": stored.get("rheology"),
            "closure": stored.get("closure"),
            "drag": stored.get("drag"),
            "walls": walls,
            "protocol": stored.get("protocol"),
            "layer": {"height_over_a": float(inputs.H_i)},
            "engine": dict(base["engine"]),
        }
    if closure is not None:
        raw["closure"] = _law_table(closure, "closure")
    if rheology is not None:
        raw["rheology"] = _law_table(rheology, "rheology")
    raw = {k: v for k, v in raw.items() if v is not None}
    return load_scene(raw, overrides or None, source_name=f"twin of {run_name(run)}")


__all__ = ["TwinInputs", "as_run", "continuum_scene", "is_particle_run", "twin_inputs"]
