"""The paper's Figs. 5 and 7 with particle points: the bottom pressure just after a step.

For a grid of steps (``J_i``, ``J_f``) and layer sizes, :func:`run_collapse` measures the
particles' bottom pressure ``P_p(0)/P_ext`` at strain 0.01 (the paper's earliest strain free
of stiffness effects) with its standard error over realisations, runs both continuum models on
each particle ensemble's own pre-step state, and :func:`figure` draws

- Fig. 5: ``P_p(0) J_i / (P_ext J_f)`` against ``J_f/J_i`` (1 is the steady-state model at
  strain 0+, ``J_i/J_f`` a layer that has fully felt the step), particle points with error
  bars, the Darcy–Reynolds (solid) and steady-state (dashed) models at the same strain;
- Fig. 7: ``DeltaP = (P_p(0)/P_ext - 1)/(J_f/J_i - 1)`` against ``H_i/ell``, the same points
  and the Darcy–Reynolds model's curves (the paper's printed DeltaP is not bounded; granflow's
  :func:`~granflow.continuum.analytic.rescaled_bottom_pressure` is the corrected one).

How the particle points are made (one *source* per ``J_i`` and size, branches per ``J_f``):

- a source is one lubricated pre-shear at ``J_i`` of ``settle + (n - 1) spacing`` strain that
  keeps a restart state every ``spacing`` strain (``particles.keep_states_every``); its last
  ``n`` states seed the ``n`` realisations of every branch from it. States ``spacing`` = 2
  strain apart are several correlation times apart (the lag-1 correlation of neighbouring
  realisations: ``benchmarks/README.md``, the rigid-limit study);
- a branch (``particles.start_from``, one store with the ``n`` realisations) re-equilibrates
  ``reeq`` strain at ``J_i`` at the branch's stiffness, then steps to ``J_f`` and records to
  ``strain`` (0.01, plus 0.03 if asked). A dilation's branches take a fixed stiffness
  ``factor k_ref`` (``k_ref``: the source's auto stiffness at its kept states, median); a
  compaction's, whose pressure rises ``J_i/J_f`` times, the auto stiffness with the overlap
  bound ``2 %/factor``. A stiffer branch is closer to the rigid limit and costs more steps
  (the stiffness dependence: ``benchmarks/README.md``, ``rigid_limit.py``). The default
  ``factor`` is 4.
- the continuum models run on each branch's twin (:func:`granflow.study.twin.continuum_scene`:
  the particles' ``H_i`` and top-wall ``kappa`` at the step), with the scene's rheology and the
  paper's gamma0 (0.48 for a dilation, 0.28 for a compaction); ``ell`` is
  :func:`~granflow.continuum.analytic.nonlocal_length` at ``J_i`` with the same numbers.

Every store is resumable and kept: rerunning the same call runs only what is missing
(interrupted stores resume from their checkpoints). By default every store is an ordinary run
store run in this process, members one after the other. With ``client=`` (a dask.distributed
client, scheduler address or scheduler file) or ``Settings.workers > 1`` (local worker
processes) every store is a one-point sweep store of :func:`granflow.sweep` (its run is
``STORE/points/0``): the realisations of a branch run on the executor's workers, a worker lost
mid-member is rerun from its checkpoint, and the same call again resumes only what is not
complete (``granflow.runs.ensemble``; a cluster needs the output folder on a file system shared
by the driver and the workers). The full grid (3 J_i x 3 sizes, N up to 1500, compactions to
J = 1e-4) is days of CPU: that form is meant for a cluster.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from granflow.errors import GranflowError

#: nominal H/a (at J = 1e-4, the paper's convention) -> (N, l_x/a): the paper's N = 600, 1000,
#: 1500 with l_x chosen as granflow's particles-dilation scene (66 a at N = 600)
SIZES: dict[float, tuple[int, float]] = {33.0: (600, 66.0), 68.0: (1000, 53.4), 140.0: (1500, 38.9)}
#: the paper's gamma0, fitted separately to dilations and compactions
GAMMA0 = {"dilation": 0.48, "compaction": 0.28}
#: steps (J_i, J_f) spanning the paper's Fig. 5 (J_ext in [1e-4, 1e-1], J_f/J_i 1e-2..1e2)
PAPER_PAIRS = ((1e-3, 1e-4), (1e-3, 1e-2), (1e-3, 1e-1), (1.6e-3, 1e-4), (1.6e-3, 1e-1),
               (1e-2, 1e-4), (1e-2, 1e-3), (1e-2, 1e-1))  # fmt: skip


@attrs.frozen
class Step:
    """One point of the grid: a step ``J_i -> J_f`` in a layer of nominal height ``height``
    (a key of the ``sizes`` mapping given to :func:`run_collapse`)."""

    J_i: float
    J_f: float
    height: float

    @property
    def kind(self) -> str:
        return "dilation" if self.J_f > self.J_i else "compaction"


def grid(
    J_initial: Iterable[float], ratios: Iterable[float], heights: Iterable[float]
) -> list[Step]:
    """Every ``(J_i, J_f = r J_i, H)``; ``J_f`` must stay in ``(0, 1)``."""
    return steps([(J_i, J_i * r) for J_i in J_initial for r in ratios], heights)


def steps(pairs: Iterable[tuple[float, float]], heights: Iterable[float]) -> list[Step]:
    """Every ``(J_i, J_f)`` of ``pairs`` at every ``H``; ``J_f`` in ``(0, 1)``, ``!= J_i``."""
    out = []
    for h in heights:
        for J_i, J_f in pairs:
            J_i, J_f = float(J_i), float(J_f)
            if not (0.0 < J_i < 1.0 and 0.0 < J_f < 1.0) or J_f == J_i:
                raise GranflowError(
                    f"collapse grid: expected J_i and J_f = r J_i in (0, 1) with r != 1, got "
                    f"J_i = {J_i:g}, J_f = {J_f:g}"
                )
            out.append(Step(J_i, J_f, float(h)))
    return out


@attrs.frozen
class Settings:
    """How the particle ensembles are made (module docstring)."""

    realizations: int = 5
    spacing: float = 2.0
    settle: float = 10.0
    reeq: float = 0.5
    strain: float = 0.01
    factor: float = 4.0
    workers: int = 1  # > 1: local worker processes (module docstring)
    extra: tuple[str, ...] = ()  # more particle overrides (e.g. the quick form's preparation)

    def __attrs_post_init__(self):
        for name in ("spacing", "reeq", "strain", "factor"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise GranflowError(f"collapse: {name} must be a positive number, got {v!r}")
        if not (isinstance(self.realizations, int) and self.realizations >= 1):
            raise GranflowError(
                f"collapse: realizations must be an integer >= 1, got {self.realizations!r}"
            )
        if self.settle < 0:
            raise GranflowError(f"collapse: settle must be >= 0, got {self.settle!r}")


def _label(x: float) -> str:
    return f"{x:g}".replace("+", "")


def source_path(out_dir: Path, J_i: float, height: float) -> Path:
    return out_dir / f"source-J{_label(J_i)}-H{_label(height)}.zarr"


def branch_path(out_dir: Path, step: Step) -> Path:
    return out_dir / f"branch-J{_label(step.J_i)}-{_label(step.J_f)}-H{_label(step.height)}.zarr"


def _size(height: float, sizes: Mapping[float, tuple[int, float]]) -> list[str]:
    if height not in sizes:
        raise GranflowError(
            f"collapse: no particle size for H/a = {height:g}; known: "
            f"{', '.join(f'{h:g}' for h in sizes)}"
        )
    n, width = sizes[height]
    return [f"particles.count={int(n)}", f"particles.width_over_a={float(width)}"]


def _source_scene(J_i: float, height: float, sizes, st: Settings):
    from granflow.scene import load_scene

    total = st.settle + (st.realizations - 1) * st.spacing
    over = [
        *_size(height, sizes),
        f"particles.preshear_strain={total}",
        f"particles.keep_states_every={st.spacing}",
        "particles.realizations=1",
        f"protocol.J_initial={J_i}",
        f"protocol.J_final={J_i}",  # the source only prepares: no step
        f"protocol.strain={st.strain}",
        f"protocol.record_profiles_at=[0, {st.strain}]",
        "engine.checkpoint_wall='5 min'",
        *st.extra,
    ]
    return load_scene("particles-dilation", over)


def _ensure(scene, path: Path, *, client, workers: int, progress: bool) -> Path:
    """Run ``scene`` into ``path``, or keep or resume what is there; the run's path: ``path``
    itself, or with ``client`` or ``workers > 1`` a one-point sweep store's ``points/0``."""
    if client is None and workers <= 1:
        from granflow.study.compare import run_or_resume

        run_or_resume(scene, path, overwrite=False, progress=progress)
        return path
    from granflow.runs.ensemble import sweep

    done = sweep(scene, [{}], path, client=client, workers=workers, progress=progress)
    failed = done.failures()
    if failed:
        first = failed[0]
        raise GranflowError(
            f"{str(path)!r}: {len(failed)} member(s) failed (member {first.get('member')}: "
            f"{first.get('message')}); rerun the same call to retry them"
        )
    return path / "points" / "0"


def _state_root(run_path: Path) -> Path:
    """Where a one-member run keeps its states: the run itself, or its member 0."""
    import zarr

    g = zarr.open_group(str(run_path), mode="r")
    if "states" not in g and "members" in g and "0" in g["members"]:
        return run_path / "members" / "0"
    return run_path


def kept_states(src: Path, st: Settings) -> list[str]:
    """The state specs of the ``realizations`` last kept states of the source run ``src``."""
    import zarr

    from granflow import states

    src = _state_root(src)
    kept = states.kept_strains(zarr.open_group(str(src), mode="r"))
    want = sorted(-k * st.spacing for k in range(st.realizations))
    missing = [s for s in want if not any(abs(s - t) < 1e-9 for t in kept)]
    if missing:
        raise GranflowError(f"source {str(src)!r} keeps no states at strains {missing}")
    return [f"{src}:{s:g}" for s in want]


def k_ref(specs: Sequence[str]) -> float:
    """The median auto stiffness of the kept states ``specs``."""
    from granflow import states
    from granflow.particles.measure import state_summary

    return float(np.median([state_summary(states.read_state(s)[0])["stiffness"] for s in specs]))


def _branch_scene(step: Step, specs: Sequence[str], k0: float, sizes, st: Settings):
    from granflow.scene import load_scene

    if step.kind == "dilation":
        stiff = [f"particles.stiffness={st.factor * k0}"]
    else:
        stiff = ["particles.stiffness='auto'", f"particles.max_overlap={0.02 / st.factor}"]
    strains = sorted({0.0, min(0.01, st.strain), st.strain})
    over = [
        *_size(step.height, sizes),
        f"particles.start_from={json.dumps(list(specs))}",
        f"particles.realizations={len(specs)}",
        f"particles.preshear_strain={st.reeq}",
        *stiff,
        f"protocol.J_initial={step.J_i}",
        f"protocol.J_final={step.J_f}",
        f"protocol.strain={st.strain}",
        f"protocol.record_profiles_at={strains}",
        f"protocol.first_record={min(1e-3, st.strain)}",
        "engine.workers=1",  # parallel members: the sweep's executor (module docstring)
        "engine.checkpoint_wall='5 min'",
        *st.extra,
    ]
    return load_scene("particles-dilation", over)


def _member_values(run, name: str, strain: float) -> np.ndarray:
    v = np.array([m.at_strain(name, strain) for m in (run.members or [run])], float)
    return v[np.isfinite(v)]


def _mean_se(v: np.ndarray) -> tuple[float, float]:
    if v.size == 0:
        return math.nan, math.nan
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
    return float(v.mean()), se


def _continuum_at(run, inputs, law: str, gamma0: float, strain: float):
    """P_p(0)/P_ext at ``strain`` of the continuum twin of the particle run ``run`` (its
    :func:`~granflow.study.twin.twin_inputs` ``inputs``) with the closure ``law``."""
    from granflow.runs.run import run as run_scene
    from granflow.study.twin import continuum_scene

    table: dict[str, Any] = {"law": law}
    if law == "darcy-reynolds":
        table["gamma0"] = gamma0
    over = [f"protocol.strain={strain}", f"protocol.record_profiles_at=[0, {strain}]"]
    scene = continuum_scene(run, closure=table, overrides=over, inputs=inputs)
    return run_scene(scene, progress=False).at_strain("Pp_bottom_over_Pext", strain)


def run_collapse(
    out_dir,
    grid_steps: Sequence[Step],
    *,
    settings: Settings | None = None,
    sizes: Mapping[float, tuple[int, float]] = SIZES,
    curves: int = 9,
    progress: bool = False,
    client=None,
) -> dict[str, Any]:
    """Run the grid's particle ensembles (resuming what is there), both continuum models on
    each, and the Darcy–Reynolds curves; write ``collapse.json`` in ``out_dir`` and return it.

    ``curves``: points of each continuum curve (0: none). ``client``: run the stores'
    members on this dask.distributed cluster (module docstring).
    """
    from granflow.runs.store import open_run
    from granflow.scene import load_scene
    from granflow.study.twin import twin_inputs

    st = settings or Settings()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = list(grid_steps)
    if not todo:
        raise GranflowError("collapse: expected at least one step, got none")
    rows = []
    sources: dict[tuple[float, float], tuple[list[str], float]] = {}
    for step in todo:
        key = (step.J_i, step.height)
        if key not in sources:
            src = source_path(out_dir, *key)
            scene = _source_scene(*key, sizes, st)
            src = _ensure(scene, src, client=client, workers=st.workers, progress=progress)
            specs = kept_states(src, st)
            sources[key] = (specs, k_ref(specs))
        specs, k0 = sources[key]
        path = branch_path(out_dir, step)
        scene = _branch_scene(step, specs, k0, sizes, st)
        run = open_run(_ensure(scene, path, client=client, workers=st.workers, progress=progress))
        inputs = twin_inputs(run)
        rh = scene.rheology
        R = float(scene.drag.resistance(rh.phi_ss(step.J_i)))
        gamma0 = GAMMA0[step.kind]
        # ell = sqrt(-gamma0 / (R J_i^2 phi_SS'(J_i))): analytic.nonlocal_length for any law
        ell = math.sqrt(-gamma0 / (R * step.J_i**2 * float(rh.dphi_ss_dJ(step.J_i))))
        row: dict[str, Any] = {
            "J_i": step.J_i,
            "J_f": step.J_f,
            "height": step.height,
            "kind": step.kind,
            "store": path.name,
            "N": scene.particles.count,
            "members": len(run.members) or 1,
            "statuses": [m.status for m in run.members] or [run.status],
            "stiffness_factor": st.factor,
            "H_i": inputs.H_i,
            "kappa": inputs.kappa,
            "ell": ell,
            "H_i_over_ell": inputs.H_i / ell,
            "gamma0": gamma0,
        }
        q = step.J_f / step.J_i
        for s in sorted({min(0.01, st.strain), st.strain}):
            p, e = _mean_se(_member_values(run, "Pp_bottom_over_Pext", s))
            dr = _continuum_at(run, inputs, "darcy-reynolds", gamma0, s)
            ss = _continuum_at(run, inputs, "steady-state", gamma0, s)
            row[f"@{s:g}"] = {
                "particles": [p, e],
                "fig5_particles": [p / q, e / q],
                "DeltaP_particles": [(p - 1.0) / (q - 1.0), e / abs(q - 1.0)],
                "darcy-reynolds": dr,
                "steady-state": ss,
                "DeltaP_darcy-reynolds": (dr - 1.0) / (q - 1.0),
                "DeltaP_steady-state": (ss - 1.0) / (q - 1.0),
            }
        rows.append(row)
    out = {
        "settings": attrs.asdict(st),
        "sizes": {f"{h:g}": list(v) for h, v in sizes.items()},
        "rows": rows,
        "curves": _curves(rows, st, curves, load_scene) if curves else [],
    }
    (out_dir / "collapse.json").write_text(json.dumps(out, indent=1, default=float))
    return out


def _curves(rows, st: Settings, n: int, load_scene) -> list[dict[str, Any]]:
    """The continuum models at strain 0.01 along each row group: against ``J_f/J_i`` at each
    (``J_i``, size)'s own ``H_i`` and ``kappa`` (Fig. 5), and against ``H_i/ell`` at each
    (``J_i``, ``J_f``) (Fig. 7, Darcy–Reynolds)."""
    from granflow.runs.run import run as run_scene

    s = min(0.01, st.strain)
    out = []

    def one(law, gamma0, J_i, J_f, H, kappa):
        over = [
            f"closure.law={law}",
            f"protocol.J_initial={J_i}",
            f"protocol.J_final={J_f}",
            f"layer.height_over_a={H}",
            f"walls.top.kappa={kappa}",
            f"protocol.strain={s}",
            f"protocol.record_profiles_at=[0, {s}]",
        ]
        if law == "darcy-reynolds":
            over.append(f"closure.gamma0={gamma0}")
        try:
            return run_scene(load_scene("dilation", over), progress=False).at_strain(
                "Pp_bottom_over_Pext", s
            )
        except GranflowError:
            return math.nan

    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["J_i"], r["height"]), []).append(r)
    for (J_i, height), rs in groups.items():
        H = float(np.mean([r["H_i"] for r in rs]))
        kappa = float(np.mean([r["kappa"] for r in rs]))
        qs = [1.0, *(r["J_f"] / J_i for r in rs)]
        ratios = np.concatenate(
            [np.geomspace(min(qs), 1.0, n)[:-1], np.geomspace(1.0, max(qs), n)[1:]]
        )
        ratios = np.unique(ratios[(ratios != 1.0) & (ratios * J_i < 1.0)])
        for law in ("darcy-reynolds", "steady-state"):
            vals = [
                one(law, GAMMA0["dilation" if q > 1 else "compaction"], J_i, q * J_i, H, kappa)
                for q in ratios
            ]
            out.append({
                "figure": 5, "law": law, "J_i": J_i, "height": height, "H_i": H,
                "kappa": kappa, "ratio": ratios.tolist(), "Pp_bottom_over_Pext": vals,
            })  # fmt: skip
    for J_i, J_f in sorted({(r["J_i"], r["J_f"]) for r in rows}):
        rs = [r for r in rows if r["J_i"] == J_i and r["J_f"] == J_f]
        ell, gamma0, q = rs[0]["ell"], rs[0]["gamma0"], J_f / J_i
        kappa = float(np.mean([r["kappa"] for r in rs]))
        xs = [r["H_i_over_ell"] for r in rs]
        x = np.geomspace(min(xs) / 3.0, max(xs) * 3.0, n)
        vals = [
            (one("darcy-reynolds", gamma0, J_i, J_f, xi * ell, kappa) - 1.0) / (q - 1.0) for xi in x
        ]
        out.append({
            "figure": 7, "law": "darcy-reynolds", "J_i": J_i, "J_f": J_f, "kappa": kappa,
            "H_i_over_ell": x.tolist(), "DeltaP": vals,
        })  # fmt: skip
    return out


def figure(result: Mapping[str, Any], path, *, strain: float = 0.01) -> Path:
    """The paper's Figs. 5 and 7 of :func:`run_collapse`'s result, side by side, at
    ``strain``: particle points (mean and one standard error over realisations), the
    Darcy–Reynolds (solid) and steady-state (dashed) models."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granflow.continuum import analytic

    key = f"@{strain:g}"
    rows = [r for r in result["rows"] if key in r]
    fig, (a5, a7) = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    groups = sorted({(r["J_i"], r["height"]) for r in rows})
    colour = {g: f"C{k % 10}" for k, g in enumerate(groups)}
    marker = {h: m for h, m in zip(sorted({g[1] for g in groups}), "osD^v<>")}
    for g in groups:
        rs = sorted((r for r in rows if (r["J_i"], r["height"]) == g), key=lambda r: r["J_f"])
        q = np.array([r["J_f"] / r["J_i"] for r in rs])
        y, e = (np.array([r[key]["fig5_particles"][k] for r in rs]) for k in (0, 1))
        lab = f"J_i = {g[0]:g}, H/a {g[1]:g} (N = {rs[0]['N']})"
        a5.errorbar(q, y, e, fmt=marker[g[1]], color=colour[g], mfc="none", label=lab)
        x = np.array([r["H_i_over_ell"] for r in rs])
        d, de = (np.array([r[key]["DeltaP_particles"][k] for r in rs]) for k in (0, 1))
        a7.errorbar(x, d, de, fmt=marker[g[1]], color=colour[g], mfc="none", label=lab)
        for r in rs:  # the models on each point's own twin, at the points
            qq = r["J_f"] / r["J_i"]
            a5.plot([qq], [r[key]["darcy-reynolds"] / qq], "_", color=colour[g], ms=12)
            a7.plot([r["H_i_over_ell"]], [r[key]["DeltaP_darcy-reynolds"]], "_",
                    color=colour[g], ms=12)  # fmt: skip
    for c in result.get("curves", []):
        g = (c["J_i"], c.get("height"))
        col = colour.get(g, "0.4")
        if c["figure"] == 5:
            q = np.asarray(c["ratio"])
            ls = "-" if c["law"] == "darcy-reynolds" else "--"
            a5.plot(q, np.asarray(c["Pp_bottom_over_Pext"], float) / q, ls, color=col, lw=1)
        else:
            a7.plot(c["H_i_over_ell"], c["DeltaP"], "-", color="0.3", lw=0.8)
    a5.axhline(1.0, color="0.6", lw=3, alpha=0.5, label="steady state at strain 0+")
    a5.set(xscale="log", yscale="log", xlabel="J_f / J_i",
           ylabel=f"P_p(0) J_i / (P_ext J_f) at strain {strain:g}",
           title="Fig. 5: bottom pressure after the step")  # fmt: skip
    xx = np.geomspace(1e-2, 1e2, 200)
    a7.plot(xx, analytic.linear_rescaled_bottom_pressure(xx), "k:", lw=1,
            label="linear theory, kappa = 0")  # fmt: skip
    a7.axhline(1.0, color="0.6", ls="--", label="steady state at strain 0+")
    tops = [r[key]["DeltaP_particles"][0] + (r[key]["DeltaP_particles"][1] or 0.0) for r in rows]
    top = max([1.1, *(t + 0.05 for t in tops if math.isfinite(t))])
    a7.set(xscale="log", xlabel="H_i / ell", ylim=(-0.05, top),
           ylabel=f"DeltaP = (P_p(0)/P_ext - 1)/(J_f/J_i - 1) at {strain:g}",
           title="Fig. 7: collapse on H_i/ell (lines: Darcy-Reynolds)")  # fmt: skip
    a5.legend(fontsize=7)
    a7.legend(fontsize=7)
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def format_table(result: Mapping[str, Any], strain: float = 0.01) -> str:
    """The rows as a text table at ``strain``."""
    key = f"@{strain:g}"
    head = ["J_i", "J_f", "H/a", "N", "n", "H_i/ell", "Pp(0)/Pext", "DR", "SS", "DeltaP", "DR"]
    lines = [" | ".join(f"{h:>12s}" for h in head)]
    for r in result["rows"]:
        v = r.get(key)
        if not v:
            continue
        p, e = v["particles"]
        d, de = v["DeltaP_particles"]
        cells = [f"{r['J_i']:g}", f"{r['J_f']:g}", f"{r['height']:g}", str(r["N"]),
                 str(r["members"]), f"{r['H_i_over_ell']:.3g}", f"{p:.3g} +- {e:.2g}",
                 f"{v['darcy-reynolds']:.3g}", f"{v['steady-state']:.3g}",
                 f"{d:.3g} +- {de:.2g}", f"{v['DeltaP_darcy-reynolds']:.3g}"]  # fmt: skip
        lines.append(" | ".join(f"{c:>12s}" for c in cells))
    return "\n".join(lines)


__all__ = [
    "GAMMA0", "PAPER_PAIRS", "SIZES", "Settings", "Step", "figure", "format_table", "grid",
    "run_collapse", "steps",
]  # fmt: skip
