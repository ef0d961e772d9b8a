"""Realisation statistics: the mean and standard error over the members of a run or of a
sweep point.

The mean and the standard error ``std(ddof=1)/sqrt(n)`` (:func:`mean_stderr`) over members:
series on the strains of the shortest member (:func:`align_series`), profiles at the profile
strains every member has, each interpolated onto the first member's ``y_over_a``
(:func:`profile_statistics`); :func:`member_statistics` gives both for a list of runs.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import attrs
import numpy as np

from granflow.runs.store import PROFILE_FIELDS, Run


def mean_stderr(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error ``std(ddof=1)/sqrt(n)`` over axis 0, ignoring NaN (NaN where
    undefined: no finite value for the mean, fewer than two for the error)."""
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    n = ok.sum(axis=0)
    filled = np.where(ok, x, 0.0)
    mean = np.full(x.shape[1:], np.nan)
    np.divide(filled.sum(axis=0), n, out=mean, where=n > 0)
    dev = np.where(ok, x - np.where(np.isfinite(mean), mean, 0.0), 0.0)
    var = np.full(x.shape[1:], np.nan)
    np.divide((dev**2).sum(axis=0), n - 1, out=var, where=n > 1)
    stderr = np.full(x.shape[1:], np.nan)
    np.divide(np.sqrt(np.where(n > 1, var, 0.0)), np.sqrt(n), out=stderr, where=n > 1)
    return mean, stderr


def align_series(
    members: Sequence[Mapping[str, np.ndarray]], names: Iterable[str]
) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """``(strain, {name: [member, record]})``: member series on the strains of the shortest
    member (members whose strains agree with it to 1e-9 are taken as they are, others are
    interpolated linearly in strain). None when a member has no record."""
    lengths = [len(m.get("strain", ())) for m in members]
    if not members or min(lengths) == 0:
        return None
    ref = np.asarray(members[int(np.argmin(lengths))]["strain"], dtype=float)
    n = ref.size
    stacked = {}
    for name in names:
        rows = []
        for m in members:
            values = m.get(name)
            if values is None:
                rows.append(np.full(n, np.nan))
                continue
            s = np.asarray(m["strain"], dtype=float)
            if np.allclose(s[:n], ref, rtol=1e-9, atol=1e-12):
                rows.append(np.asarray(values[:n], dtype=float))
            elif np.all(np.diff(s) >= 0):
                rows.append(np.interp(ref, s, values))
            else:
                rows.append(np.full(n, np.nan))
        stacked[name] = np.vstack(rows)
    return ref, stacked


def profile_statistics(profs: Sequence[Mapping[str, np.ndarray]]):
    """``(strain, y_over_a, {field: mean}, {field: stderr})`` of member profiles at the
    profile strains every member has, or None."""
    if not profs or any(not p or p["strain"].size == 0 for p in profs):
        return None
    common = [
        s for s in profs[0]["strain"] if all(np.any(np.isclose(p["strain"], s)) for p in profs)
    ]
    if not common:
        return None
    y0 = profs[0]["y_over_a"]
    ys, means, errs = [], {f: [] for f in PROFILE_FIELDS[1:]}, {f: [] for f in PROFILE_FIELDS[1:]}
    for s in common:
        y = y0[int(np.argmin(np.abs(profs[0]["strain"] - s)))]
        stack: dict[str, list[np.ndarray]] = {f: [] for f in means}
        for p in profs:
            k = int(np.argmin(np.abs(p["strain"] - s)))
            yk = p["y_over_a"][k]
            ok = np.isfinite(yk)
            for f in stack:
                if ok.sum() < 2:
                    stack[f].append(np.full(y.shape, np.nan))
                    continue
                yy, vv = yk[ok], p[f][k][ok]
                order = np.argsort(yy)
                inside = np.interp(y, yy[order], vv[order], left=np.nan, right=np.nan)
                stack[f].append(np.where(np.isfinite(y), inside, np.nan))
        ys.append(y)
        for f in stack:
            m, e = mean_stderr(np.vstack(stack[f]))
            means[f].append(m)
            errs[f].append(e)
    return (
        np.asarray(common, dtype=float),
        np.vstack(ys),
        {f: np.vstack(v) for f, v in means.items()},
        {f: np.vstack(v) for f, v in errs.items()},
    )


@attrs.frozen
class MemberStatistics:
    """The mean and standard error over members: ``series`` / ``series_stderr`` on
    ``series["strain"]``; ``profiles`` (``strain``, ``y_over_a``, ``phi``, ``Pp_over_Pext``)
    and ``profiles_stderr``; ``n`` members."""

    n: int
    series: dict[str, np.ndarray]
    series_stderr: dict[str, np.ndarray]
    profiles: dict[str, np.ndarray]
    profiles_stderr: dict[str, np.ndarray]
    units: dict[str, str]


def member_statistics(runs: Sequence[Run]) -> MemberStatistics | None:
    """Realisation statistics of ``runs`` (members with records; None when there is none)."""
    runs = [r for r in runs if r.series and len(r.series.get("strain", ())) > 0]
    if not runs:
        return None
    names = [n for n in runs[0].series if n != "strain"]
    aligned = align_series([r.series for r in runs], names)
    if aligned is None:
        return None
    ref, stacked = aligned
    series, stderr = {"strain": ref}, {"strain": ref}
    for name in names:
        series[name], stderr[name] = mean_stderr(stacked[name])
    profiles: dict[str, np.ndarray] = {}
    profiles_stderr: dict[str, np.ndarray] = {}
    prof = profile_statistics([r.profiles for r in runs])
    if prof is not None:
        strain, y, means, errs = prof
        profiles = {"strain": strain, "y_over_a": y, **means}
        profiles_stderr = {"strain": strain, **errs}
    return MemberStatistics(len(runs), series, stderr, profiles, profiles_stderr, runs[0].units)


__all__ = [
    "MemberStatistics",
    "align_series",
    "mean_stderr",
    "member_statistics",
    "profile_statistics",
]
