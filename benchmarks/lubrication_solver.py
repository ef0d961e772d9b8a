"""Assembly and solve of the lubricated resistance system: time per step and accuracy per solver.

For each N (mobile disks) a random dense bidisperse packing (area fraction 0.78, overlaps up to
2 % of the diameter, a few gaps of 1e-8) between two frozen-particle walls is advanced for a
short trajectory (box width 60 a, the paper's geometry: the layer grows in height with N) with
the pair list fixed (so the sparsity pattern is reused, as between two neighbour-list rebuilds
of the engine): forces are normal contact springs plus the top-wall load, the step moves the
fastest disk by 1e-3 a relative to the affine flow. The trajectory is made once with a
reference solve (CHOLMOD if installed, else SuperLU, refactorised at every step); every solver
then replays the same states, interleaved step by step so that all see the same machine load
(assembly + solve per step, CG warm-started from its own last solution), and is compared with
the reference velocities. Times are medians over the steps, wall clock (``us/p-step``: assembly
+ solve per mobile disk) and CPU (``cpu us``, the process time: on this shared 2-core machine
the wall clock of the larger solves is inflated by other processes; the verdict uses CPU time,
the measure quoted for LF_DEM).

Solvers: SuperLU with its ordering reused (``superlu``) or recomputed (``superlu-fresh``),
granflow's numba LDL^T (``ldl``, SuperLU's ordering), CHOLMOD simplicial/supernodal with the
symbolic analysis reused, ``numba``: ``solve_lubricated`` (assembly, numba LDL and factor
reuse in one numba call, what a numba time loop would call), cholespy (CHOLMOD in a wheel,
analysis at every step), block-Jacobi CG at two tolerances, and ``+reuse``: CG preconditioned
by the last factorisation, refactorised only when that takes more than 12 iterations.

Run: ``python benchmarks/lubrication_solver.py [--sizes 300 600 1500 3000] [--steps 30]``.
Prints a table and writes ``benchmarks/results/lubrication_solver.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_THREAD_LIMIT", "1")  # CHOLMOD supernodal: no oversubscription

import numpy as np
import scipy.sparse.linalg as spla

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "particles"))

from lubrication_packings import dense_packing, pair_list, set_extreme_gaps  # noqa: E402

from granflow.particles.assembly import build_pattern  # noqa: E402
from granflow.particles.direct_solvers import _DirectSolver, cholmod_available  # noqa: E402
from granflow.particles.lubricated_solve import solve_lubricated  # noqa: E402
from granflow.particles.resistance import LubricatedSystem  # noqa: E402

K_N = 1.0e4  # contact stiffness (engine units): overlaps ~1e-2 at pressures ~1e2
P_EXT = 1.0e2  # J_ext = 1e-2
#: solvers in order of preference at equal speed (no BLAS/OpenMP threads, fewest dependencies)
PREFERENCE = [
    "cholmod",
    "cholmod-supernodal",
    "cholmod+reuse",
    "ldl",
    "ldl+reuse",
    "numba",
    "superlu",
    "superlu+reuse",
    "cholespy",
    "cg tol=1e-10",
]
WIDTH = 60.0  # box width l_x/a: the paper's layers are 45-75 a wide and grow in height with N


class SuperLUFresh(_DirectSolver):
    """SuperLU with the ordering recomputed at every step (to show what the reuse saves)."""

    name = "superlu-fresh"

    def new_pattern(self, indptr, indices, n):
        self._indptr, self._indices, self._n = indptr, indices, n

    def factor(self, data):
        import scipy.sparse as sp

        a = sp.csc_matrix((data, self._indices, self._indptr), shape=(self._n, self._n))
        self._lu = spla.splu(
            a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )

    def solve(self, rhs):
        return self._lu.solve(rhs)


def spring_forces(pos, rad, pairs, width, nm, ts):
    """Normal contact springs ``K_N * overlap``: forces/torques on mobile disks, wall force."""
    i, j = pairs[:, 0], pairs[:, 1]
    d = pos[j] - pos[i]
    d[:, 0] -= width * np.rint(d[:, 0] / width)
    r = np.sqrt(np.sum(d * d, axis=1))
    ov = np.maximum(rad[i] + rad[j] - r, 0.0)
    f = (K_N * ov / r)[:, None] * d  # on j
    n = len(rad)
    fx = np.bincount(j, f[:, 0], n) - np.bincount(i, f[:, 0], n)
    fy = np.bincount(j, f[:, 1], n) - np.bincount(i, f[:, 1], n)
    force = np.column_stack([fx, fy])
    wall_y = force[ts:, 1].sum() - P_EXT * width
    return force[:nm].copy(), wall_y


def make_trajectory(n, steps, seed, ref_method):
    rng = np.random.default_rng(seed)
    pos, rad, nm, ts, width, _ = dense_packing(n, 0.78, rng, width=WIDTH)
    pairs = pair_list(pos, rad, nm, width)
    set_extreme_gaps(pos, rad, pairs, nm, width, rng, n_tiny=max(2, n // 100))
    kappa_lx = 6 * np.pi * (len(rad) - ts)
    s = LubricatedSystem(nm, ts, len(rad), method=ref_method, reuse_factor=False)
    states, refs = [], []
    for _ in range(steps):
        force, wall_y = spring_forces(pos, rad, pairs, width, nm, ts)
        kw = dict(
            shear=1.0,
            u_top=pos[ts:, 1].mean(),
            force=force,
            wall_force_y=wall_y,
            kappa_lx=kappa_lx,
        )
        states.append((pos.copy(), kw))
        s.assemble(pos, rad, pairs, width, **kw)
        u, vy = s.solve()
        refs.append(np.append(u.ravel(), vy))
        vmax = np.abs(u[:, :2]).max()
        dt = 1e-3 / max(vmax, 1e-3)
        pos[:nm, 0] += dt * (u[:, 0] + pos[:nm, 1])
        pos[:nm, 1] += dt * u[:, 1]
        pos[ts:, 1] += dt * vy
        pos[ts:, 0] += dt * kw["u_top"]
        pos[:, 0] %= width
    xi = _gaps(pos, rad, pairs, width)
    geom = dict(
        n_mobile=nm,
        n_total=len(rad),
        pairs=len(pairs),
        contacts=int((xi < 0).sum()),
        min_gap=float(xi[xi > 0].min()),
        max_overlap_over_diameter=float(-xi.min() / 2),
    )
    return (rad, nm, ts, width, pairs), states, refs, geom


def _gaps(pos, rad, pairs, width):
    i, j = pairs[:, 0], pairs[:, 1]
    d = pos[j] - pos[i]
    d[:, 0] -= width * np.rint(d[:, 0] / width)
    return 2 * np.sqrt(np.sum(d * d, axis=1)) / (rad[i] + rad[j]) - 2


class NumbaPath:
    """``solve_lubricated`` (assembly + numba LDL + factor reuse in one numba call), with the
    interface of :class:`LubricatedSystem` that ``replay`` uses; its assembly time is inside
    the solve column."""

    def __init__(self, nm, ts, n):
        self.sys = LubricatedSystem(nm, ts, n)
        self.nm, self.ts, self.n = nm, ts, n
        self.info = self.sys.info
        self.state = None

    def set_pairs(self, pairs):
        self.state = self.sys.numba_state(pairs)

    def assemble(self, pos, rad, pairs, width, **kw):
        self._args = (pos, rad, pairs, width, kw)

    def solve(self):
        pos, rad, pairs, width, kw = self._args
        nm, n = self.nm, self.n
        force = np.zeros((n, 2))
        force[:nm] = kw["force"]
        vel, omega = np.zeros((n, 2)), np.zeros(n)
        _, vy, status = solve_lubricated(
            force, np.zeros(n), pos, rad, pairs, width, 6 * np.pi * rad[:nm],
            8 * np.pi * rad[:nm] ** 3, nm, self.ts, kw["shear"], kw["u_top"],
            kw["wall_force_y"], kw["kappa_lx"], self.state, vel, omega,
        )  # fmt: skip
        assert status == 0
        prm = self.state.prm
        self.info.iterations = int(prm.iterations)
        self.info.stats["factorisations"] = int(prm.factorisations)
        u = np.column_stack(
            [vel[:nm, 0] - kw["shear"] * pos[:nm, 1], vel[:nm, 1], omega[:nm] + 0.5 * kw["shear"]]
        )
        return u, vy


def _make(method, problem, opts):
    rad, nm, ts = problem[:3]
    if method == "numba":
        return NumbaPath(nm, ts, len(rad))
    if method == "superlu-fresh":
        s = LubricatedSystem(nm, ts, len(rad), method="superlu", **opts)
        s.direct = SuperLUFresh()
    else:
        s = LubricatedSystem(nm, ts, len(rad), method=method, **opts)
    return s


def replay(methods, problem, states, refs):
    """Every solver on the same states, interleaved step by step (same machine load)."""
    rad, nm, _, width, pairs = problem
    systems, acc = [], []
    for m, o in methods:
        s = _make(m, problem, o)
        t0 = time.perf_counter()
        s.set_pairs(pairs)
        t_pattern = time.perf_counter() - t0
        # first step (symbolic analysis / ordering / CG cold start), timed apart
        pos, kw = states[0]
        t0 = time.perf_counter()
        s.assemble(pos, rad, pairs, width, **kw)
        s.solve()
        t_first = time.perf_counter() - t0
        systems.append(s)
        acc.append(
            dict(t_pattern=t_pattern, t_first=t_first, asm=[], sol=[], cpu=[], it=[], err=0.0)
        )
    for (pos, kw), ref in zip(states[1:], refs[1:]):
        for s, a in zip(systems, acc):
            c0 = time.process_time()
            t0 = time.perf_counter()
            s.assemble(pos, rad, pairs, width, **kw)
            t1 = time.perf_counter()
            u, vy = s.solve()
            t2 = time.perf_counter()
            c2 = time.process_time()
            a["asm"].append(t1 - t0)
            a["sol"].append(t2 - t1)
            a["cpu"].append(c2 - c0)
            a["it"].append(s.info.iterations)
            x = np.append(u.ravel(), vy)
            a["err"] = max(a["err"], float(np.abs(x - ref).max() / np.abs(ref).max()))
    rows = []
    for (m, o), s, a in zip(methods, systems, acc):
        # medians over the steps: the machine is shared, the median is robust to other load
        t_a, t_s = float(np.median(a["asm"])), float(np.median(a["sol"]))
        it = a["it"]
        rows.append(
            dict(
                method=m,
                label=m
                + (f" tol={o['cg_tol']:.0e}" if "cg_tol" in o else "")
                + ("+reuse" if o.get("reuse_factor") else ""),
                factorisations=s.info.stats["factorisations"],
                pattern_ms=1e3 * a["t_pattern"],
                first_step_ms=1e3 * a["t_first"],
                assembly_ms=1e3 * t_a,
                solve_ms=1e3 * t_s,
                solve_ms_mean=1e3 * float(np.mean(a["sol"])),
                us_per_particle_step=1e6 * (t_a + t_s) / nm,
                cpu_us_per_particle_step=1e6 * float(np.median(a["cpu"])) / nm,
                cg_iterations_mean=float(np.mean(it)) if max(it) else None,
                cg_iterations_max=int(max(it)) if max(it) else None,
                fallbacks=s.info.stats["fallbacks"],
                max_rel_velocity_error=a["err"],
            )
        )
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[300, 600, 1500, 3000])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument(
        "--out", default=str(ROOT / "benchmarks" / "results" / "lubrication_solver.json")
    )
    args = ap.parse_args(argv)
    has_chol = cholmod_available()
    ref_method = "cholmod" if has_chol else "superlu"
    plain = {"reuse_factor": False}  # refactorise at every step
    methods = [("superlu", plain), ("superlu", {"reuse_factor": True}), ("superlu-fresh", plain)]
    methods += [("ldl", plain), ("ldl", {"reuse_factor": True}), ("numba", {})]
    if has_chol:
        methods += [
            ("cholmod", plain),
            ("cholmod", {"reuse_factor": True}),
            ("cholmod-supernodal", plain),
        ]
    try:
        import cholespy  # noqa: F401

        methods.append(("cholespy", plain))
    except ImportError:
        pass
    methods += [("cg", {"cg_tol": 1e-8}), ("cg", {"cg_tol": 1e-10})]
    # compile the kernels outside the timings
    build_pattern(1, 1, 1, np.zeros((0, 2), dtype=np.int64))
    warm = make_trajectory(60, 3, 0, ref_method)
    replay(methods, *warm[:3])

    rows = []
    for n in args.sizes:
        t0 = time.perf_counter()
        problem, states, refs, geom = make_trajectory(n, args.steps, args.seed + n, ref_method)
        print(
            f"N={n}: {geom['pairs']} pairs, {geom['contacts']} contacts, min gap "
            f"{geom['min_gap']:.1e}, max overlap/diameter {geom['max_overlap_over_diameter']:.3f}"
            f" (prepared in {time.perf_counter() - t0:.1f} s)"
        )
        for r in replay(methods, problem, states, refs):
            r["N"] = n
            r.update(geom)
            rows.append(r)

    head = (
        f"{'N':>5} {'solver':<22} {'asm ms':>7} {'solve ms':>8} {'us/p-step':>9} {'cpu us':>6} "
        f"{'CG it':>9} {'fb':>3} {'vel err':>8} {'1st ms':>7} {'pattern ms':>10}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        it = (
            f"{r['cg_iterations_mean']:.0f}/{r['cg_iterations_max']}"
            if r["cg_iterations_mean"]
            else "-"
        )
        print(
            f"{r['N']:>5} {r['label']:<22} {r['assembly_ms']:7.3f} {r['solve_ms']:8.3f} "
            f"{r['us_per_particle_step']:9.2f} {r['cpu_us_per_particle_step']:6.2f} "
            f"{it:>9} {r['fallbacks']:>3} "
            f"{r['max_rel_velocity_error']:8.1e} {r['first_step_ms']:7.2f} {r['pattern_ms']:10.2f}"
        )
    # the verdict: fastest at N = 600 and 1500 among the solvers as accurate as a direct solve;
    # kept: the first of PREFERENCE (simplest, no threads first) within 10 % of the fastest at
    # both sizes (timing noise on this shared machine is about that)
    key = "cpu_us_per_particle_step"
    verdict = {}
    within = {}
    for n in (600, 1500):
        ok = [r for r in rows if r["N"] == n and r["max_rel_velocity_error"] <= 1e-10]
        if not ok:
            continue
        ok.sort(key=lambda r: r[key])
        best = ok[0]
        verdict[n] = best["label"]
        within[n] = {r["label"] for r in ok if r[key] <= 1.1 * best[key]}
        nxt = f", next {ok[1]['label']} x{ok[1][key] / best[key]:.2f}" if len(ok) > 1 else ""
        print(
            f"N={n}: fastest at direct-solver accuracy (velocity error <= 1e-10): "
            f"{best['label']} ({best[key]:.2f} us CPU per particle-step{nxt})"
        )
    kept = next((m for m in PREFERENCE if all(m in w for w in within.values())), None)
    if kept is None and verdict:
        kept = verdict.get(600)
    print(f"kept (LubricatedSystem method='auto'): {kept}")
    out = dict(
        verdict=verdict,
        kept=kept,
        benchmark="lubrication_solver",
        machine=dict(python=platform.python_version(), cpu_count=os.cpu_count()),
        settings=dict(steps=args.steps, seed=args.seed, k_n=K_N, P_ext=P_EXT, phi=0.78),
        reference=ref_method,
        rows=rows,
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
