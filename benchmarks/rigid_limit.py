"""The particle early transient against stiffness, and its rigid limit (the paper's question).

One long lubricated pre-shear at ``J_i`` (the *source*) keeps a restart state every
``--spacing`` strain (``particles.keep_states_every``); each kept state after the first
``--settle`` strain seeds one realisation. Each stiffness is one run store with those
realisations: a branch (``particles.start_from``) that pre-shears ``--reeq`` strain at ``J_i``
(the layer settles at the new stiffness: its drainage time ``H^2/D`` is about 0.2 strain at
J = 1.6e-3), then steps ``J_ext`` to ``J_f`` and records up to ``--strain``. A dilation's
branches take the fixed stiffness ``f k_ref`` (``k_ref``: the source's auto stiffness at its
kept states, median); a compaction's, whose pressure rises ``J_i/J_f`` times, the auto
stiffness with the overlap bound ``2 %/f``. ``--set``/``--tag`` make an ingredient run (another
contact damping, lubrication shift, kappa ...), reported apart.

The analysis tabulates ``P_p(0)/P_ext`` (the bottom wall's load; the profiles' bottom slab
beside it) at strains 0.01, 0.03, 0.1 and 1 against the stiffness (mean and standard error over
the realisations, the lag-1 correlation of neighbouring realisations), extrapolates to the rigid
limit linearly in ``1/k`` and with an elastic relaxation whose time falls as ``1/k``, fits gamma0
(``granflow calibrate gamma0``) to each stiffness window by window, and runs both continuum
closures on the source's own pre-step state (H_i, the top wall's kappa) with the paper's and
granflow's own rheology. It writes a JSON and a figure.

Every stage is resumable: rerunning the same command continues the stores that are not
complete (``granflow.run(..., resume=True)``) and skips the complete ones.

    python benchmarks/rigid_limit.py source  --case dilation --count 150    # 28 strain
    python benchmarks/rigid_limit.py branch  --case dilation --count 150 --factor 1 2 4 8 16
    python benchmarks/rigid_limit.py branch  --case dilation --count 150 --factor 1 \
        --tag dashpot --set 'particles.contact_damping="relaxation_time"'
    python benchmarks/rigid_limit.py analyse --case dilation --count 150    # table, JSON, figure
    python benchmarks/rigid_limit.py all --quick                            # a few minutes

Results: ``benchmarks/results/rigid_limit_<case>[_N<count>|_quick].json`` and ``.png``, the
stores under ``benchmarks/results/rigid_limit/<case>[_N<count>|_quick]/`` (the source store
keeps its states, so a later session can branch more realisations or stiffnesses from it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

import granflow
from granflow.runs.store import open_run

HERE = Path(__file__).resolve().parent
RESULTS = Path(os.environ.get("GRANFLOW_BENCH_RESULTS", HERE / "results"))

CASES = {
    # the paper's Fig. 4 dilation and the compaction of the built-in scenes
    "dilation": {"scene": "particles-dilation", "J_i": 1.6e-3, "J_f": 0.1},
    "compaction": {"scene": "particles-compaction", "J_i": 1e-2, "J_f": 1e-4},
}
STRAINS = (0.01, 0.03, 0.1, 1.0)


def _tag(args) -> str:
    """``dilation``, ``dilation_N150`` (another size), ``dilation_quick``."""
    if args.quick:
        return args.case + "_quick"
    return args.case + ("" if args.count == 600 else f"_N{args.count}")


def _dirs(args) -> Path:
    d = RESULTS / "rigid_limit" / _tag(args)
    d.mkdir(parents=True, exist_ok=True)
    return d


def _size(args) -> list[str]:
    if args.quick:
        return ["particles.count=150", "particles.width_over_a=20"]
    return [f"particles.count={args.count}", f"particles.width_over_a={args.width}"]


def _run(scene, out: Path):
    """Run ``scene`` into ``out``, resuming an incomplete store; a complete one is kept."""
    if out.exists():
        try:
            st = open_run(out).status
        except Exception:
            st = "broken"
        if st == "complete":
            print(f"  {out.name}: complete, kept")
            return open_run(out)
        if st != "broken":
            try:
                print(f"  {out.name}: {st}, resuming")
                return granflow.run(None, out, resume=True, progress=False)
            except granflow.GranflowError as exc:
                print(f"  {out.name}: cannot resume ({exc}); starting again")
        granflow.run(scene, out, overwrite=True, progress=False)
        return open_run(out)
    t0 = time.perf_counter()
    run = granflow.run(scene, out, progress=False)
    print(f"  {out.name}: {run.status} in {time.perf_counter() - t0:.0f} s")
    return run


def source(args) -> Path:
    c = CASES[args.case]
    d = _dirs(args)
    n = args.realizations
    total = args.settle + (n - 1) * args.spacing
    over = [
        *_size(args),
        f"particles.preshear_strain={total}",
        f"particles.keep_states_every={args.spacing}",
        "particles.realizations=1",
        f"protocol.J_initial={c['J_i']}",
        f"protocol.J_final={c['J_f']}",
        f"protocol.strain={args.strain}",
        f"protocol.record_profiles_at={list(STRAINS_UPTO(args.strain))}",
        "engine.checkpoint_wall='5 min'",
    ]
    scene = granflow.load_scene(c["scene"], over)
    out = d / "source.zarr"
    print(f"source: {c['scene']} pre-shear {total} strain, a state every {args.spacing}")
    _run(scene, out)
    return out


def STRAINS_UPTO(end: float):
    return [0.0, *[s for s in STRAINS if s < end], end]


def _kept(src: Path, n: int, spacing: float, offset: int = 0) -> list[float]:
    """The strains of the ``n`` kept states used as realisations: the last ``n``, or the ``n``
    before the last ``offset`` (more realisations for a stiffness run before)."""
    import zarr

    from granflow import states

    strains = states.kept_strains(zarr.open_group(str(src), mode="r"))
    want = [-(k + offset) * spacing for k in range(n)]
    missing = [s for s in want if not any(abs(s - t) < 1e-9 for t in strains)]
    if missing:
        raise SystemExit(f"{src} keeps no states at {missing}: run the source stage first")
    return sorted(want)


def k_ref(src: Path, strains) -> float:
    """The median auto stiffness of the source at its kept states."""
    from granflow.study.collapse import k_ref as median_stiffness

    return median_stiffness([f"{src}:{s:g}" for s in strains])


def _stiffness(args, f: float, k0: float) -> list[str]:
    """The stiffness of branch ``f``: a fixed ``f k_ref`` for a dilation (the pressure only
    falls after the step); for a compaction, whose pressure rises ``J_i/J_f`` times, the auto
    stiffness with the overlap bound ``2 % / f`` (it stiffens at once on the pressure rise)."""
    if CASES[args.case]["J_f"] > CASES[args.case]["J_i"]:
        return [f"particles.stiffness={f * k0}"]
    return ["particles.stiffness='auto'", f"particles.max_overlap={0.02 / f}"]


def branch(args) -> None:
    c = CASES[args.case]
    d = _dirs(args)
    src = Path(os.path.relpath(d / "source.zarr"))  # specs relative to the working directory
    strains = _kept(src, args.realizations, args.spacing, args.offset)
    # k_ref from the states of the default set, whatever this call's offset
    k0 = k_ref(src, _kept(src, args.realizations + args.offset, args.spacing))
    print(f"branches from {src.name}: {len(strains)} states, k_ref = {k0:.4g}")
    for f in args.factor:
        over = [
            *_size(args),
            f"particles.start_from={json.dumps([f'{src}:{s:g}' for s in strains])}",
            f"particles.realizations={len(strains)}",
            f"particles.preshear_strain={args.reeq}",
            *_stiffness(args, f, k0),
            f"protocol.J_initial={c['J_i']}",
            f"protocol.J_final={c['J_f']}",
            f"protocol.strain={args.strain}",
            f"protocol.record_profiles_at={list(STRAINS_UPTO(args.strain))}",
            "protocol.first_record=1e-3",
            f"engine.workers={args.workers}",
            "engine.checkpoint_wall='5 min'",
        ]
        over += list(args.set or [])
        scene = granflow.load_scene(c["scene"], over)
        tag = f"k{f:g}" + (f".o{args.offset}" if args.offset else "")
        tag += f"_{args.tag}" if args.tag else ""
        print(f"stiffness {f:g} k_ref = {f * k0:.4g}:")
        _run(scene, d / f"{tag}.zarr")


def mean_se(v) -> list:
    """``[mean, standard error, n]`` over the finite values of ``v`` (NaN where undefined)."""
    from granflow.runs.statistics import mean_stderr

    v = np.asarray(v, float)
    mean, se = mean_stderr(v)
    return [float(mean), float(se), int(np.isfinite(v).sum())]


def _member_values(run, name: str, strain: float) -> np.ndarray:
    return np.array([m.at_strain(name, strain) for m in run.members])


def _fit_rigid(x, y, e):
    """Weighted linear fit ``y = y0 + b x`` (x = k_ref/k); ``(y0, se(y0), b, chi2/dof)``."""
    x, y, e = (np.asarray(v, float) for v in (x, y, e))
    ok = np.isfinite(y) & np.isfinite(e) & (e > 0)
    x, y, e = x[ok], y[ok], e[ok]
    if x.size < 2:
        return math.nan, math.nan, math.nan, math.nan
    w = 1.0 / e**2
    A = np.vstack([np.ones_like(x), x]).T
    cov = np.linalg.inv(A.T @ (A * w[:, None]))
    p = cov @ (A.T @ (w * y))
    r = y - A @ p
    dof = max(x.size - 2, 1)
    chi2 = float(np.sum(w * r**2) / dof)
    # inflate by the scatter when it exceeds the errors (chi2/dof > 1)
    scale = math.sqrt(max(chi2, 1.0))
    return float(p[0]), float(math.sqrt(cov[0, 0]) * scale), float(p[1]), chi2


def _fit_relaxation(strain, p0, f, y, e) -> dict:
    """``y = P_inf + (p0 - P_inf) exp(-strain f / tau_1)``: the pressure left by an elastic
    unloading whose relaxation time ``tau_1 / f`` falls as ``1/k`` (``f = k / k_ref``; ``p0``
    the value before any relaxation, ``J_f / J_i``). ``P_inf`` is the rigid limit."""
    from scipy.optimize import curve_fit

    f, y, e = (np.asarray(v, float) for v in (f, y, e))

    def model(f, P_inf, tau_1):
        return P_inf + (p0 - P_inf) * np.exp(-strain * f / tau_1)

    try:
        p, cov = curve_fit(model, f, y, sigma=e, absolute_sigma=True,
                           p0=[float(y[-1]), 0.03], maxfev=20000)  # fmt: skip
    except (RuntimeError, ValueError) as exc:
        return {"error": str(exc)}
    chi2 = float(np.sum(((y - model(f, *p)) / e) ** 2) / max(f.size - 2, 1))
    err = np.sqrt(np.abs(np.diag(cov))) * math.sqrt(max(chi2, 1.0))
    return {"rigid": float(p[0]), "stderr": float(err[0]), "tau_at_kref": float(p[1]),
            "tau_stderr": float(err[1]), "chi2_per_dof": chi2}  # fmt: skip


def _groups(d: Path) -> list[list[Path]]:
    """The branch stores of ``d`` grouped by stiffness and ingredient: ``k4.zarr`` with its
    continuations on earlier states ``k4.o5.zarr`` (``--offset``), ``k1_dashpot.zarr`` alone."""
    groups: dict[tuple[str, str], list[Path]] = {}
    for store in sorted(d.glob("k*.zarr"), key=lambda p: (len(p.stem), p.stem)):
        name, _, tag = store.stem.partition("_")
        groups.setdefault((name.split(".o")[0], tag), []).append(store)
    return list(groups.values())


#: scene keys that may differ between the stores of one ensemble: which states seed the
#: members, how many, and how the run is executed (not what it computes)
POOLABLE = (
    "particles.start_from",
    "particles.realizations",
    "engine.workers",
    "engine.checkpoint_wall",
)


class _Pooled:
    """The members of one or several stores of one stiffness and ingredient as one ensemble:
    ``members``, the scene of the first, and the series' mean and standard error over all
    members (on the records every member has: the stores share their J schedule)."""

    def __init__(self, stores: list[Path]):
        self.runs = [open_run(s) for s in stores]
        self.name = "+".join(s.name for s in stores)
        self.scene = self.runs[0].scene
        # only complete members enter the statistics (a store stopped mid-way and resumed
        # later: its finished members count now, the rest when they finish)
        self.all_members = [m for r in self.runs for m in r.members]
        self.members = [m for m in self.all_members if m.status == "complete"]
        from granflow.study.compare import flatten

        ref = flatten(self.scene)
        for r in self.runs[1:]:  # keys of an older store's scene missing: their defaults
            other = flatten(r.scene)
            diff = [k for k in set(ref) & set(other) if ref[k] != other[k]]
            diff = [k for k in diff if k not in POOLABLE]
            if diff:
                raise SystemExit(f"{self.name}: the stores' scenes differ in {sorted(diff)}")

    def _stack(self) -> dict[str, np.ndarray]:
        ser = [m.series for m in self.members if m.series.get("strain") is not None]
        ser = [s for s in ser if s["strain"].size]  # a member not started yet
        n = min(s["strain"].size for s in ser)
        strain = ser[0]["strain"][:n]
        for s in ser:
            if not np.allclose(s["strain"][:n], strain):
                raise SystemExit(f"{self.name}: members recorded at different strains")
        names = set.intersection(*(set(s) for s in ser)) - {"strain"}
        out = {k: np.vstack([s[k][:n] for s in ser]) for k in names}
        out["strain"] = strain
        return out

    @property
    def series(self) -> dict[str, np.ndarray]:
        st = self._stack()
        return {k: (v if k == "strain" else np.nanmean(v, axis=0)) for k, v in st.items()}

    @property
    def series_stderr(self) -> dict[str, np.ndarray]:
        st = self._stack()
        n = len(self.members)
        return {
            k: np.nanstd(v, axis=0, ddof=1) / math.sqrt(n)
            for k, v in st.items()
            if k != "strain" and n > 1
        }


def analyse(args) -> dict:
    c = CASES[args.case]
    d = _dirs(args)
    src = d / "source.zarr"
    strains = _kept(src, args.realizations, args.spacing)
    k0 = k_ref(src, strains)
    rows = []
    for group in _groups(d):
        run = _Pooled(group)
        if not run.members:
            continue
        stiff = run.scene["particles"]["stiffness"]
        if stiff == "auto":  # a compaction: the overlap bound sets the stiffness
            k = k0 * 0.02 / float(run.scene["particles"]["max_overlap"])
        else:
            k = float(stiff)
        tag = group[0].stem.partition("_")[2]
        part = run.scene["particles"]
        row = {
            "store": run.name,
            "stores": [g.name for g in group],
            "ingredient": tag,
            "contact_damping": part.get("contact_damping", "lubrication"),
            "lubrication_shift": part.get("lubrication_shift", True),
            "kappa": run.scene.get("walls", {}).get("top", {}).get("kappa"),
            "stiffness": k,
            "factor": k / k0,
            "members": len(run.members),
            "statuses": [m.status for m in run.all_members],
        }
        over = []
        for m in run.members:
            ov = m.series.get("max_overlap")
            if ov is not None and ov.size:
                over.append(float(np.nanmax(ov)))
        row["max_overlap_after_step"] = max(over) if over else math.nan
        for name in ("Pp_bottom_over_Pext", "Pp_mean_over_Pext", "H_over_a"):
            for s in (0.0, *STRAINS):
                ms = mean_se(_member_values(run, name, s))
                if ms[2]:
                    row[f"{name}@{s:g}"] = ms
        row["profiles"] = {f"{s:g}": member_profiles(run, s) for s in STRAINS}
        row["bottom_slab"] = {}
        for s in STRAINS:
            pr = row["profiles"].get(f"{s:g}")
            if pr:
                row["bottom_slab"][f"{s:g}"] = [pr["Pp_over_Pext"][0], pr["Pp_over_Pext_se"][0]]
        # neighbouring realisations (states spaced args.spacing apart): lag-1 correlation
        v = _member_values(run, "Pp_bottom_over_Pext", 0.01)
        if np.isfinite(v).sum() > 3:
            dv = v - np.nanmean(v)
            row["lag1_correlation_Pp_bottom@0.01"] = float(
                np.nansum(dv[1:] * dv[:-1]) / np.nansum(dv * dv)
            )
        rows.append(row)
    rows.sort(key=lambda r: (r["ingredient"], r["stiffness"]))
    ingredients = [r for r in rows if r["ingredient"]]
    rows = [r for r in rows if not r["ingredient"]]  # the stiffness scan at the defaults
    rigid = {}
    for name in ("Pp_bottom_over_Pext", "Pp_mean_over_Pext"):
        for s in (0.0, *STRAINS):
            key = f"{name}@{s:g}"
            pts = [(1.0 / r["factor"], *r[key][:2]) for r in rows if key in r]
            if len(pts) >= 2:
                x, y, e = zip(*pts)
                y0, se, slope, chi2 = _fit_rigid(x, y, e)
                rigid[key] = {"rigid": y0, "stderr": se, "slope_per_kref_over_k": slope,
                              "chi2_per_dof": chi2}  # fmt: skip
    relax = {}
    for name in ("Pp_bottom_over_Pext", "Pp_mean_over_Pext"):
        for s in STRAINS:
            key = f"{name}@{s:g}"
            pts = [(r["factor"], *r[key][:2]) for r in rows if key in r]
            if len(pts) >= 3:
                relax[key] = _fit_relaxation(s, c["J_f"] / c["J_i"], *zip(*pts))
    # the continuum models on the source's own pre-step state, for the comparison
    models = continuum_reference(args, src, strains)
    complete = [
        [d / n for n in r["stores"]] for r in rows if all(x == "complete" for x in r["statuses"])
    ]
    windows = gamma0_windows(d, complete)
    out = {
        "case": args.case,
        "quick": bool(args.quick),
        "count": 150 if args.quick else args.count,
        "width_over_a": 20.0 if args.quick else args.width,
        "J_i": c["J_i"],
        "J_f": c["J_f"],
        "k_ref": k0,
        "source_states": strains,
        "reequilibration_strain": args.reeq,
        "rows": rows,
        "ingredients": ingredients,
        "gamma0_windows": windows,
        "rigid_limit": rigid,
        "rigid_limit_relaxation": relax,
        "continuum": models,
    }
    _print(out)
    path = RESULTS / f"rigid_limit_{_tag(args)}.json"
    path.write_text(json.dumps(out, indent=1, default=float))
    figure(out, d, path.with_suffix(".png"))
    print(f"written {path} and its figure")
    return out


#: the steady law of granflow's own lubricated particles (N = 150, J = 1e-3, 1e-2, 1e-1:
#: benchmarks/lubricated_steady_states.py, its free fit)
GRANFLOW_RHEOLOGY = {"phi_c": 0.7934, "K": 0.583, "beta": 0.453}


def pre_step_state(src: Path, strains, scene_name: str) -> tuple[float, float, float]:
    """``(H_i/a, kappa, phi)`` of the source's kept states at ``strains``, averaged."""
    from granflow import states
    from granflow.particles.measure import state_summary

    part_scene = granflow.load_scene(scene_name)
    summ = [state_summary(states.read_state(f"{src}:{s}")[0], part_scene) for s in strains]
    return tuple(float(np.mean([d[k] for d in summ])) for k in ("H_over_a", "kappa", "phi"))


def paper_gamma0(J_i: float, J_f: float) -> float:
    """The paper's gamma0: 0.48 for a dilation, 0.28 for a compaction."""
    return 0.48 if J_f > J_i else 0.28


def continuum_run(law, J_i, J_f, H_i, kappa, strain, rheology=None, extra=()):
    """One continuum run of the closure ``law`` on a particle layer's pre-step state (its
    ``H_i`` and the top wall's ``kappa``), the paper's gamma0 for Darcy–Reynolds, the scene's
    rheology updated by ``rheology``; records profiles at the table's strains up to
    ``strain``."""
    base = granflow.load_scene("dilation" if J_f > J_i else "compaction")
    over = [
        f"closure.law={law}",
        f"protocol.J_initial={J_i}",
        f"protocol.J_final={J_f}",
        f"layer.height_over_a={H_i}",
        f"walls.top.kappa={kappa}",
        f"protocol.strain={strain}",
        f"protocol.record_profiles_at={list(STRAINS_UPTO(strain))}",
    ]
    over += [f"rheology.{k}={v}" for k, v in (rheology or {}).items()]
    if law == "darcy-reynolds":
        over.append(f"closure.gamma0={paper_gamma0(J_i, J_f)}")
    return granflow.run(base.with_overrides([*over, *extra]), progress=False)


def continuum_reference(args, src: Path, strains) -> dict:
    """Both continuum closures on the source's own pre-step state (H_i and the top wall's
    kappa of the kept states, averaged), with the scene's rheology (the paper's K, beta) and
    with granflow's own particle rheology, the paper's gamma0: P_p(0)/P_ext and the series
    at the table's strains."""
    c = CASES[args.case]
    H_i, kappa, phi_i = pre_step_state(src, strains, c["scene"])
    gamma0 = paper_gamma0(c["J_i"], c["J_f"])
    out = {"H_i": H_i, "phi_i_particles": phi_i, "kappa": kappa, "gamma0": gamma0}
    rheologies = {"paper": {}, "granflow": GRANFLOW_RHEOLOGY}
    for rname, rh in rheologies.items():
        for law in ("darcy-reynolds", "steady-state"):
            run = continuum_run(law, c["J_i"], c["J_f"], H_i, kappa, max(args.strain, 1.0), rh)
            key = f"{law}/{rname}"
            out[key] = {f"{s:g}": run.at_strain("Pp_bottom_over_Pext", s) for s in (0.0, *STRAINS)}
            out[key + "/series"] = {
                n: run.series[n].tolist() for n in ("strain", "Pp_bottom_over_Pext", "H_over_a")
            }
            pr = run.profiles
            out[key + "/profiles"] = {
                f"{s:g}": {
                    "y_over_a": pr["y_over_a"][k][np.isfinite(pr["y_over_a"][k])].tolist(),
                    "Pp_over_Pext": pr["Pp_over_Pext"][k][np.isfinite(pr["y_over_a"][k])].tolist(),
                }
                for k, s in enumerate(pr["strain"])
            }
    return out


#: strain windows over which gamma0 is fitted to the particle runs
WINDOWS = ((0.01, 0.03), (0.03, 0.1), (0.1, 1.0))


def gamma0_windows(d: Path, stores: list[list[Path]]) -> list[dict]:
    """gamma0 of the Darcy-Reynolds closure fitted (``granflow calibrate gamma0``, P_p(0),
    H - H_i and the profiles) to the stiffness scan's stores jointly, strain window by strain
    window, with the paper's rheology and with granflow's own (``granflow_rheology.toml``
    beside the stores): one gamma0 describes the particles only if the windows agree."""
    from granflow.study.calibrate import calibrate_closure
    from granflow.study.cli import read_law_table

    own = RESULTS / "rigid_limit" / "granflow_rheology.toml"
    rheologies = {"paper": None}
    if own.exists():
        rheologies["granflow"] = read_law_table(own, "rheology")
    out = []
    for name, rheo in rheologies.items():
        for lo, hi in WINDOWS:
            for group in stores:  # one stiffness at a time: the stiffest is the rigid limit's
                label = "+".join(g.name for g in group)
                try:
                    fit = calibrate_closure(
                        list(group), rheology=rheo, min_strain=lo, max_strain=hi
                    ).joint
                except granflow.GranflowError as exc:
                    out.append({"rheology": name, "window": [lo, hi], "store": label,
                                "error": str(exc)})  # fmt: skip
                    continue
                out.append({
                    "rheology": name, "window": [lo, hi], "store": label,
                    "gamma0": fit.parameters["gamma0"], "stderr": fit.errors["gamma0"],
                    "chi2_per_dof": fit.chi2 / max(fit.dof, 1), "n_points": fit.n_points,
                })  # fmt: skip
    return out


def member_profiles(run, strain: float) -> dict:
    """Mean and standard error over the members of the profiles at ``strain`` (each member's
    profile on its own slabs, interpolated onto the first member's)."""
    rows_p, rows_phi = [], []
    y0 = None
    for m in run.members:
        pr = m.profiles
        if not pr or pr["strain"].size == 0:
            continue
        k = int(np.argmin(np.abs(pr["strain"] - strain)))
        if abs(pr["strain"][k] - strain) > 1e-9:
            continue
        y = pr["y_over_a"][k]
        ok = np.isfinite(y)
        if y0 is None:
            y0 = y[ok]
        rows_p.append(np.interp(y0, y[ok], pr["Pp_over_Pext"][k][ok]))
        rows_phi.append(np.interp(y0, y[ok], pr["phi"][k][ok]))
    if not rows_p:
        return {}
    P, F = np.vstack(rows_p), np.vstack(rows_phi)
    n = P.shape[0]

    def se(x):
        return x.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.full(x.shape[1], np.nan)

    return {
        "y_over_a": y0.tolist(),
        "Pp_over_Pext": P.mean(axis=0).tolist(),
        "Pp_over_Pext_se": se(P).tolist(),
        "phi": F.mean(axis=0).tolist(),
        "phi_se": se(F).tolist(),
        "members": n,
    }


def figure(out: dict, d: Path, path: Path) -> None:
    """P_p(0)/P_ext against strain per stiffness (mean and band of one standard error) with
    both continuum models; the P_p(y) profiles at 0.01 and 0.1; P_p(0)/P_ext at 0.01 against
    k_ref/k with the rigid-limit fit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 4, figsize=(18, 4.2))
    cmap = plt.get_cmap("viridis")
    rows = out["rows"]
    for i, r in enumerate(rows):
        run = _Pooled([d / n for n in r["stores"]])
        s = run.series["strain"]
        m = run.series["Pp_bottom_over_Pext"]
        e = run.series_stderr.get("Pp_bottom_over_Pext", np.zeros_like(m))
        col = cmap(i / max(len(rows) - 1, 1))
        lab = f"particles, k = {r['factor']:g} k_ref"
        ok = s > 0
        ax[0].plot(s[ok], m[ok], color=col, label=lab)
        ax[0].fill_between(s[ok], (m - e)[ok], (m + e)[ok], color=col, alpha=0.25)
        for j, strain in enumerate((0.01, 0.1)):
            pr = r.get("profiles", {}).get(f"{strain:g}")
            if pr:
                y, p, pe = (
                    np.asarray(pr[k]) for k in ("y_over_a", "Pp_over_Pext", "Pp_over_Pext_se")
                )
                ax[1 + j].plot(p, y, color=col, label=lab)
                ax[1 + j].fill_betweenx(y, p - pe, p + pe, color=col, alpha=0.25)
    models = (("darcy-reynolds/paper", "k-"), ("steady-state/paper", "k--"),
              ("darcy-reynolds/granflow", "r-"), ("steady-state/granflow", "r--"))  # fmt: skip
    for key, style in models:
        ser = out["continuum"].get(key + "/series")
        if ser:
            s = np.asarray(ser["strain"])
            ok = s > 0
            ax[0].plot(s[ok], np.asarray(ser["Pp_bottom_over_Pext"])[ok], style, lw=1, label=key)
        for j, strain in enumerate((0.01, 0.1)):
            pr = out["continuum"].get(key + "/profiles", {}).get(f"{strain:g}")
            if pr:
                ax[1 + j].plot(pr["Pp_over_Pext"], pr["y_over_a"], style, lw=1, label=key)
    title = f"{out['case']}: J {out['J_i']:g} -> {out['J_f']:g}, N = {out['count']}"
    ax[0].set(xscale="log", xlabel="strain after the step", ylabel="P_p(0) / P_ext", title=title)
    for j, strain in enumerate((0.01, 0.1)):
        ax[1 + j].set(
            xlabel="P_p(y) / P_ext", ylabel="y / a", title=f"profiles at strain {strain:g}"
        )
    x = [1.0 / r["factor"] for r in rows if "Pp_bottom_over_Pext@0.01" in r]
    y = [r["Pp_bottom_over_Pext@0.01"][0] for r in rows if "Pp_bottom_over_Pext@0.01" in r]
    e = [r["Pp_bottom_over_Pext@0.01"][1] for r in rows if "Pp_bottom_over_Pext@0.01" in r]
    ax[3].errorbar(x, y, e, fmt="o", label="particles at strain 0.01")
    for j, r in enumerate(out.get("ingredients", [])):
        v = r.get("Pp_bottom_over_Pext@0.01")
        if v:
            ax[3].errorbar([1.0 / r["factor"]], [v[0]], [v[1]], fmt="^v<>dp"[j % 6],
                           label=f"{r['ingredient']} (k = {r['factor']:g} k_ref)")  # fmt: skip
        run = _Pooled([d / n for n in r["stores"]])
        s = run.series["strain"]
        ok = s > 0
        ax[0].plot(s[ok], run.series["Pp_bottom_over_Pext"][ok], ls="--", lw=1,
                   label=f"{r['ingredient']}, k = {r['factor']:g} k_ref")  # fmt: skip
    fit = out["rigid_limit"].get("Pp_bottom_over_Pext@0.01")
    if fit:
        xx = np.linspace(0, max(x), 20)
        ax[3].plot(
            xx, fit["rigid"] + fit["slope_per_kref_over_k"] * xx, "C0:", label="linear in 1/k"
        )
        ax[3].errorbar([0], [fit["rigid"]], [fit["stderr"]], fmt="s", color="C0")
    rel = out.get("rigid_limit_relaxation", {}).get("Pp_bottom_over_Pext@0.01", {})
    if "rigid" in rel:
        p0 = out["J_f"] / out["J_i"]
        xx = np.linspace(1.0 / 32.0, max(x), 60)
        yy = rel["rigid"] + (p0 - rel["rigid"]) * np.exp(-0.01 / xx / rel["tau_at_kref"])
        ax[3].plot(xx, yy, "C2-", lw=1, label="elastic relaxation ~ 1/k")
        ax[3].errorbar([0], [rel["rigid"]], [rel["stderr"]], fmt="D", color="C2")
    for key, style in (("darcy-reynolds/paper", "k-"), ("darcy-reynolds/granflow", "r-")):
        v = out["continuum"].get(key, {}).get("0.01")
        if v is not None:
            ax[3].axhline(v, ls=style[1:], color=style[0], lw=1, label=key)
    ax[3].set(xlabel="k_ref / k", ylabel="P_p(0)/P_ext at strain 0.01", xlim=(-0.05, None),
              title="rigid limit")  # fmt: skip
    for a in ax:
        a.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _print(out: dict) -> None:
    print(f"\n{out['case']}: J {out['J_i']:g} -> {out['J_f']:g}, k_ref = {out['k_ref']:.4g}")
    head = ["k/k_ref", "n", "max ov"] + [f"Pp(0)@{s:g}" for s in STRAINS]
    print(" | ".join(f"{h:>16s}" for h in head))
    for r in out["rows"]:
        cells = [f"{r['factor']:.3g}", str(r["members"]), f"{r['max_overlap_after_step']:.3g}"]
        for s in STRAINS:
            v = r.get(f"Pp_bottom_over_Pext@{s:g}")
            cells.append(f"{v[0]:.3g} +- {v[1]:.2g}" if v else "-")
        print(" | ".join(f"{x:>16s}" for x in cells))
    for r in out.get("ingredients", []):
        cells = [f"{r['ingredient']} {r['factor']:.3g}", str(r["members"]),
                 f"{r['max_overlap_after_step']:.3g}"]  # fmt: skip
        for s in STRAINS:
            v = r.get(f"Pp_bottom_over_Pext@{s:g}")
            cells.append(f"{v[0]:.3g} +- {v[1]:.2g}" if v else "-")
        print(" | ".join(f"{x:>16s}" for x in cells))
    for w in out.get("gamma0_windows", []):
        if "gamma0" in w:
            print(f"gamma0 fitted to {w['store']} over strain {w['window'][0]:g}-"
                  f"{w['window'][1]:g} ({w['rheology']} rheology): {w['gamma0']:.3g} +- "
                  f"{w['stderr']:.2g} (chi2/dof {w['chi2_per_dof']:.2g})")  # fmt: skip
    cells = ["rigid (relaxation)", "", ""]
    for s in STRAINS:
        v = out.get("rigid_limit_relaxation", {}).get(f"Pp_bottom_over_Pext@{s:g}", {})
        cells.append(f"{v['rigid']:.3g} +- {v['stderr']:.2g}" if "rigid" in v else "-")
    print(" | ".join(f"{x:>16s}" for x in cells))
    cells = ["rigid (1/k->0)", "", ""]
    for s in STRAINS:
        v = out["rigid_limit"].get(f"Pp_bottom_over_Pext@{s:g}")
        cells.append(f"{v['rigid']:.3g} +- {v['stderr']:.2g}" if v else "-")
    print(" | ".join(f"{x:>16s}" for x in cells))
    for law in ("darcy-reynolds/paper", "steady-state/paper", "darcy-reynolds/granflow",
                "steady-state/granflow"):  # fmt: skip
        m = out["continuum"].get(law, {})
        cells = [law, "", ""] + [f"{m.get(f'{s:g}', math.nan):.3g}" for s in STRAINS]
        print(" | ".join(f"{x:>16s}" for x in cells))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("stage", choices=["source", "branch", "analyse", "all"])
    ap.add_argument("--case", choices=sorted(CASES), default="dilation")
    ap.add_argument("--quick", action="store_true", help="N = 150 in a 20 a box, 4 states")
    ap.add_argument("--count", type=int, default=600)
    ap.add_argument("--width", type=float, default=None, help="l_x/a (66 at N = 600; H/a ~ 33)")
    ap.add_argument("--realizations", type=int, default=None, help="kept states used (10)")
    ap.add_argument(
        "--offset",
        type=int,
        default=0,
        help="skip the last OFFSET states (more realisations: stores k<f>.o<OFFSET>)",
    )
    ap.add_argument("--spacing", type=float, default=None, help="strain between states (2)")
    ap.add_argument("--settle", type=float, default=None, help="pre-shear before the first (10)")
    ap.add_argument("--reeq", type=float, default=None, help="re-equilibration strain (0.5)")
    ap.add_argument("--strain", type=float, default=1.0, help="strain after the step")
    ap.add_argument("--factor", type=float, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--tag", default="", help="suffix of the branch stores (ingredient runs)")
    ap.add_argument("--set", action="append", help="more scene overrides for the branches")
    args = ap.parse_args(argv)
    q = args.quick
    if args.width is None:  # H/a about 33 whatever N: l_x = 66 a at N = 600
        args.width = round(66.0 * args.count / 600.0, 6)
    args.realizations = args.realizations or (4 if q else 10)
    args.spacing = args.spacing or (1.0 if q else 2.0)
    args.settle = args.settle if args.settle is not None else (2.0 if q else 10.0)
    args.reeq = args.reeq if args.reeq is not None else (0.25 if q else 0.5)
    if args.stage in ("source", "all"):
        source(args)
    if args.stage in ("branch", "all"):
        branch(args)
    if args.stage in ("analyse", "all"):
        analyse(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
