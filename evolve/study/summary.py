"""Tables and claim tests of a sweep: ``summary.csv``, ``convergence.csv``, ``claims.json``.

Rows are the per-episode dicts of ``results.csv`` (``policy``, ``noise``, ``run``,
``success``, ``steps``, ``drive``, ``collect``, ``rest``, ``bound_steps``, ...).  A failed
episode counts its full step budget in the step statistics and in the herding efficiency
(median of ``bound_steps / steps``; empty where rows carry no ``bound_steps``).

Two units of replication.  Episode-level statistics (``success_ci_low``, the ``test``
entries of the claims) treat every episode as independent.  The episodes of one evolved
network share that network, so the run-level ones (columns and entries ending in
``_runs``) count each run once: its episodes reduced to their mean.  A hand-written
baseline is one fixed policy evaluated once (no run id), so its units are its episodes.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from typing import Any

import numpy as np

from shepherd2d.metrics import EpisodeMetrics, efficiency, summarise

from .stats import (
    bootstrap_ci,
    cluster_bootstrap_ci,
    compare_run_means,
    compare_runs,
    mann_whitney_u,
    spearman,
    spearman_p,
)

BOOT_SEED = 12345
"""Seed of every bootstrap in the summary."""
N_BOOT = 2000


def _group(rows: Sequence[dict[str, Any]]) -> dict[tuple[str, float], list[dict[str, Any]]]:
    out: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((str(r["policy"]), float(r["noise"])), []).append(r)
    return out


def _units(group: Sequence[dict[str, Any]], key: str) -> list[list[float]]:
    """``key`` of the episodes in ``group`` by unit of replication: one list per run id
    (an evolved network), or one per episode for rows without a run id (a baseline)."""
    by_run: dict[Any, list[float]] = {}
    out: list[list[float]] = []
    for r in group:
        run = r.get("run", "")
        if run in ("", None):
            out.append([float(r[key])])
        else:
            by_run.setdefault(run, []).append(float(r[key]))
    return [by_run[k] for k in sorted(by_run, key=str)] + out


def _episode(row: dict[str, Any]) -> EpisodeMetrics:
    """A results row as the episode it records (distances absent from hand-made tables
    are NaN: the summary below does not use them)."""
    return EpisodeMetrics(
        seed=int(row.get("seed", 0)),
        success=bool(int(row["success"])),
        steps=int(row["steps"]),
        final_gcm_goal=float(row.get("final_gcm_goal", math.nan)),
        mean_sheep_goal=float(row.get("mean_sheep_goal", math.nan)),
        mean_gcm_goal=float(row.get("mean_gcm_goal", math.nan)),
        drive=int(row["drive"]),
        collect=int(row["collect"]),
        rest=int(row["rest"]),
        switches=int(row["switches"]),
        dog_path=float(row.get("dog_path", math.nan)),
        stalled_steps=int(row.get("stalled_steps", 0) or 0),
        final_route_goal=float(row["final_route_goal"]) if row.get("final_route_goal") else None,
        bound_steps=_whole_or_none(row.get("bound_steps")),
    )


def _whole_or_none(value: Any) -> int | None:
    """A ``bound_steps`` cell: None when absent or empty (a table older than the column)."""
    return None if value is None or value == "" else int(value)


def rows_efficiency(rows: Sequence[dict[str, Any]]) -> float:
    """Herding efficiency of some results rows (median of ``bound_steps / steps``; a
    failure's steps are its whole budget already); NaN when a row has no bound."""
    value = efficiency([_episode(r) for r in rows]) if rows else None
    return math.nan if value is None else value


def summarise_group(group: Sequence[dict[str, Any]], seed: int = BOOT_SEED) -> dict[str, Any]:
    """:func:`shepherd2d.metrics.summarise` of the episodes in ``group`` (success rate,
    steps, behaviour frequencies), plus what a sweep adds: bootstrap CIs of the success
    rate and of the mean steps, the steps' sd and the number of runs pooled.  The
    ``*_ci_*_runs`` columns are the same intervals resampling whole runs
    (:func:`~evolve.study.stats.cluster_bootstrap_ci`; for a baseline, its episodes)."""
    base = summarise([_episode(r) for r in group])
    success = np.array([float(bool(int(r["success"]))) for r in group])
    steps = np.array([float(r["steps"]) for r in group])
    s_lo, s_hi = bootstrap_ci(success, n_boot=N_BOOT, seed=seed)
    t_lo, t_hi = bootstrap_ci(steps, n_boot=N_BOOT, seed=seed)
    sr_lo, sr_hi = cluster_bootstrap_ci(_units(group, "success"), n_boot=N_BOOT, seed=seed)
    tr_lo, tr_hi = cluster_bootstrap_ci(_units(group, "steps"), n_boot=N_BOOT, seed=seed)
    runs = sorted({r["run"] for r in group if r.get("run", "") not in ("", None)})
    won = base["median_steps_success"]
    return {
        "episodes": base["episodes"],
        "runs": len(runs),
        "success_rate": base["success_rate"],
        "success_ci_low": s_lo,
        "success_ci_high": s_hi,
        "success_ci_low_runs": sr_lo,
        "success_ci_high_runs": sr_hi,
        "mean_steps": base["mean_steps"],
        "sd_steps": float(steps.std(ddof=1)) if len(steps) > 1 else 0.0,
        "steps_ci_low": t_lo,
        "steps_ci_high": t_hi,
        "steps_ci_low_runs": tr_lo,
        "steps_ci_high_runs": tr_hi,
        "median_steps": base["median_steps"],
        "median_steps_success": math.nan if won is None else won,
        "drive_frequency": base["drive_frequency"],
        "collect_frequency": base["collect_frequency"],
        "rest_frequency": base["rest_frequency"],
        "mean_switches": base["mean_switches"],
        "median_bound_steps": _nan_if_none(base["median_bound_steps"]),
        "efficiency": _nan_if_none(base["efficiency"]),
    }


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else value


def summarise_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (policy, noise); the networks of all runs pooled as ``nn``."""
    order = {"nn": 0, "strombom": 1, "cadsheep": 2}
    out = []
    for (policy, noise), group in sorted(
        _group(rows).items(), key=lambda kv: (order.get(kv[0][0], 9), kv[0][0], kv[0][1])
    ):
        out.append({"policy": policy, "noise": noise, **summarise_group(group)})
    return out


def convergence_rows(
    histories: dict[tuple[float, int], list[dict[str, float]]],
) -> list[dict[str, Any]]:
    """Per (level, run, generation): best, mean, median, worst fitness of the generation."""
    out = []
    for (level, run), hist in sorted(histories.items()):
        for h in hist:
            out.append(
                {
                    "noise": level,
                    "run": run,
                    "generation": int(h["generation"]),
                    "best": h["best"],
                    "mean": h["mean"],
                    "median": h["median"],
                    "worst": h["worst"],
                    "best_so_far": h["best_so_far"],
                }
            )
    return out


def plateau_generation(best: Sequence[float], fraction: float = 0.9, tail: int = 5) -> int:
    """First generation (1-based) whose best fitness reaches ``fraction`` of the way from
    generation 1 to the plateau (the mean of the last ``tail`` generations)."""
    b = list(best)
    final = statistics.fmean(b[-tail:])
    target = b[0] + fraction * (final - b[0])
    for g, v in enumerate(b, start=1):
        if v >= target:
            return g
    return len(b)  # pragma: no cover - the tail mean is reached by some generation


def _mw(x: Sequence[float], y: Sequence[float]) -> dict[str, float]:
    t = mann_whitney_u(x, y)
    return {"U": t.u1, "z": t.z, "p": t.p, "n1": t.n1, "n2": t.n2}


def _runs_test(a: Sequence[list[float]], b: Sequence[list[float]]) -> dict[str, float]:
    """Welch's t on the run means (:func:`~evolve.study.stats.compare_run_means`): ``diff`` is
    mean(a) - mean(b) with its 95 % CI, ``runs`` and ``units_b`` the units per side."""
    t = compare_run_means(a, b)
    return {
        "diff": t.diff,
        "ci_low": t.ci_low,
        "ci_high": t.ci_high,
        "t": t.t,
        "df": t.df,
        "p": t.p,
        "runs": t.runs_a,
        "units_b": t.runs_b,
    }


def claims(rows: Sequence[dict[str, Any]], conv: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The paper's claims (a)-(e) as numbers and Mann-Whitney tests (see docs/RESULTS.md).

    Beside every episode-level ``test`` of the networks against a baseline, ``test_runs``
    (and ``nn_vs_strombom_runs``) is the run-level test (:func:`_runs_test`); claim (d)'s
    networks against networks adds ``test_runs``, the exact Mann-Whitney of
    :func:`~evolve.study.stats.compare_runs`."""
    groups = _group(rows)
    levels = sorted({lv for _, lv in groups})
    out: dict[str, Any] = {}

    def col(policy: str, level: float, key: str) -> list[float]:
        return [float(r[key]) for r in groups.get((policy, level), [])]

    def units(policy: str, lvs: Sequence[float], key: str) -> list[list[float]]:
        """Runs of ``policy`` (a run is a (level, run) pair) or its episodes (baseline)."""
        return [u for lv in lvs for u in _units(groups.get((policy, lv), []), key)]

    # (a) success of the networks, and against Strombom
    per = []
    for lv in levels:
        nn, sb = col("nn", lv, "success"), col("strombom", lv, "success")
        per.append(
            {
                "noise": lv,
                "nn_success": statistics.fmean(nn),
                "strombom_success": statistics.fmean(sb) if sb else None,
                "runs_at_100pct": _runs_at_full(groups.get(("nn", lv), [])),
                "nn_vs_strombom": _mw(nn, sb) if sb else None,
                "nn_vs_strombom_runs": (
                    _runs_test(units("nn", [lv], "success"), units("strombom", [lv], "success"))
                    if sb
                    else None
                ),
            }
        )
    out["a_success"] = {
        "levels": per,
        "levels_nn_100pct": sum(p["nn_success"] == 1.0 for p in per),
        "levels_nn_ge_95pct": sum(p["nn_success"] >= 0.95 for p in per),
        "n_levels": len(per),
    }

    # (b), (c) steps against a baseline
    for key, base in (("b_steps_vs_strombom", "strombom"), ("c_steps_vs_cadsheep", "cadsheep")):
        per = []
        for lv in levels:
            nn, bs = col("nn", lv, "steps"), col(base, lv, "steps")
            if not bs:
                continue
            m_nn, m_b = statistics.fmean(nn), statistics.fmean(bs)
            per.append(
                {
                    "noise": lv,
                    "nn_mean_steps": m_nn,
                    f"{base}_mean_steps": m_b,
                    "reduction": 1.0 - m_nn / m_b,
                    "test": _mw(nn, bs),
                    "test_runs": _runs_test(units("nn", [lv], "steps"), units(base, [lv], "steps")),
                }
            )
        entry: dict[str, Any] = {"levels": per}
        if per:
            entry["mean_reduction"] = statistics.fmean(p["reduction"] for p in per)
            entry["levels_nn_significantly_fewer"] = sum(
                p["test"]["p"] < 0.05 and p["test"]["z"] < 0 for p in per
            )
            entry["levels_nn_significantly_fewer_runs"] = sum(
                p["test_runs"]["p"] < 0.05 and p["test_runs"]["diff"] < 0 for p in per
            )
        out[key] = entry
    high = [lv for lv in levels if lv >= 0.9 - 1e-9]
    nn_hi = [s for lv in high for s in col("nn", lv, "steps")]
    cs_hi = [s for lv in high for s in col("cadsheep", lv, "steps")]
    if high and nn_hi and cs_hi:
        out["c_steps_vs_cadsheep"]["high_noise"] = {
            "levels": high,
            "nn_mean_steps": statistics.fmean(nn_hi),
            "cadsheep_mean_steps": statistics.fmean(cs_hi),
            "reduction": 1.0 - statistics.fmean(nn_hi) / statistics.fmean(cs_hi),
            "test": _mw(nn_hi, cs_hi),
            "test_runs": _runs_test(units("nn", high, "steps"), units("cadsheep", high, "steps")),
        }

    # (d) rest frequency against noise, one value per evolved network (the unit of replication)
    per_run: dict[tuple[float, Any], list[float]] = {}
    for (policy, lv), group in groups.items():
        if policy != "nn":
            continue
        for r in group:
            per_run.setdefault((lv, r["run"]), [0.0, 0.0])
            acc = per_run[(lv, r["run"])]
            acc[0] += float(r["rest"])
            acc[1] += float(r["drive"]) + float(r["collect"]) + float(r["rest"])
    xs = [lv for (lv, _), _ in sorted(per_run.items())]
    ys = [a[0] / (a[1] or 1.0) for _, a in sorted(per_run.items())]
    entry = {
        "per_level_mean_rest": {
            str(lv): statistics.fmean(y for x, y in zip(xs, ys, strict=True) if x == lv)
            for lv in levels
            if lv in xs
        },
        "spearman_rho": spearman(xs, ys) if len(set(xs)) > 1 else math.nan,
        "spearman_p": spearman_p(xs, ys) if len(set(xs)) > 1 else math.nan,
        "n_networks": len(xs),
    }
    if len(levels) > 1:
        lo = [y for x, y in zip(xs, ys, strict=True) if x == levels[0]]
        hi = [y for x, y in zip(xs, ys, strict=True) if x == levels[-1]]
        rt = compare_runs([[y] for y in hi], [[y] for y in lo])
        entry["lowest_vs_highest"] = {
            "low": levels[0],
            "high": levels[-1],
            "test": _mw(hi, lo),
            "test_runs": {
                "U": rt.u,
                "p": rt.p,
                "runs_high": rt.runs_a,
                "runs_low": rt.runs_b,
                "method": rt.method,
            },
        }
    out["d_rest_frequency"] = entry

    # (e) plateau of the GA: generation reaching 90% of the way to the plateau; gen 5 vs last
    by_run: dict[tuple[float, int], list[float]] = {}
    for r in conv:
        by_run.setdefault((float(r["noise"]), int(r["run"])), []).append(float(r["best"]))
    per = []
    for lv in levels:
        runs = [b for (x, _), b in sorted(by_run.items()) if x == lv]
        if not runs:
            continue
        gens = [plateau_generation(b) for b in runs]
        g5 = min(5, len(runs[0])) - 1
        entry_lv = {
            "noise": lv,
            "median_plateau_generation": float(np.median(gens)),
            "plateau_generations": gens,
            "best_gen1_mean": statistics.fmean(b[0] for b in runs),
            "best_gen5_mean": statistics.fmean(b[g5] for b in runs),
            "best_last_mean": statistics.fmean(b[-1] for b in runs),
        }
        if len(runs) > 1:
            entry_lv["gen5_vs_last"] = _mw([b[g5] for b in runs], [b[-1] for b in runs])
        per.append(entry_lv)
    all_gens = [g for p in per for g in p["plateau_generations"]]
    runs_all = [b for _, b in sorted(by_run.items())]
    pooled = None
    if len(runs_all) > 1 and len(runs_all[0]) >= 5:
        pooled = {
            "best_gen5_mean": statistics.fmean(b[4] for b in runs_all),
            "best_last_mean": statistics.fmean(b[-1] for b in runs_all),
            "gen5_vs_last": _mw([b[4] for b in runs_all], [b[-1] for b in runs_all]),
        }
    out["e_plateau"] = {
        "levels": per,
        "median_plateau_generation": float(np.median(all_gens)) if all_gens else math.nan,
        "share_runs_plateau_by_gen5": (
            sum(g <= 5 for g in all_gens) / len(all_gens) if all_gens else math.nan
        ),
        "pooled": pooled,
        "definition": "first generation whose best fitness is >= gen1 + 0.9 * (mean of the "
        "last 5 generations' best - gen1)",
    }
    return _clean(out)


def _runs_at_full(group: Sequence[dict[str, Any]]) -> int:
    by: dict[Any, list[float]] = {}
    for r in group:
        by.setdefault(r["run"], []).append(float(r["success"]))
    return sum(all(v == 1.0 for v in s) for s in by.values())


def _clean(x: Any) -> Any:
    """NaN -> None, numpy scalars -> Python, for JSON."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return None if math.isnan(v) else v
    if isinstance(x, np.integer):
        return int(x)
    return x
