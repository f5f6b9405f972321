"""The paper's claims under each open reading: ``python -m evolve.sweep --sensitivity``.

The same sweep (:func:`evolve.study.sweep.run_sweep`, the selection protocol and all) is run once
per *variant*: each actuation-noise reading of Eqs. 15-16 at the scenario's step budget,
and the default reading again under a longer budget.  Each variant is an ordinary sweep in
its own sub-folder (``<out>/<reading>-<budget>/``), so it resumes like one; afterwards every
claim of every variant gets a verdict in ``<out>/claims.csv``.

Verdicts (one statistic and one p-value per claim; runs, not episodes, are the unit):

- (a) "100 % success at most levels": statistic = share of levels at which the pooled
  networks reach >= 95 % held-out success.  *holds* > 0.5, *partly* > 0, else *does not*;
  no test (p-value empty).
- (b) "50-70 % fewer steps than Strombom": statistic = mean over runs of a run's relative
  reduction in mean steps, ``1 - run mean / Strombom's mean at its level`` (same held-out
  seeds); p = two-sided one-sample t-test of those reductions against 0.  *holds*: p < 0.05
  and reduction >= 0.40 (the claimed range less 10 points), *partly*: p < 0.05 and
  0 < reduction < 0.40, else *does not*.
- (c) "about 27 % fewer steps than CAD-SHEEP at noise >= 0.9": the same against CAD-SHEEP
  over the runs at levels >= 0.9; *holds* needs reduction >= 0.17 (*untested* without such
  a level).
- (d) "rest frequency grows with noise": statistic = Spearman's rho between level and a
  network's rest share, one value per network; p = its p.  *holds*: rho > 0 and p < 0.05,
  *partly*: rho > 0 and the highest level's networks rest significantly more than the
  lowest's (Mann-Whitney), else *does not*.
- (e) "evolution plateaus within 3-5 generations": statistic = median plateau generation
  (:func:`evolve.study.summary.plateau_generation`); p = Mann-Whitney of generation 5's best
  against the last generation's, all runs pooled.  *holds*: median <= 5 and p >= 0.05,
  *partly*: median <= 5 but the later gain is significant, else *does not*.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import statistics
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from scipy import stats as sps

from shepherd2d.fileio import write_text_atomic
from shepherd2d.params import NOISE_MODELS

from ..core.config import SweepConfig
from .sweep import csv_text

READINGS: tuple[str, ...] = ("displacement", "heading", "influence", "calibrated")
"""The readings the study compares (``literal`` is left out: Strombom never succeeds
under it from Act = 0.1 on, docs/MODEL.md)."""
LONG_BUDGET = 3000
"""The longer step budget the default reading is run under as well."""
CLAIMS_COLUMNS = ("reading", "budget", "claim", "verdict", "statistic", "p_value", "runs")
ALPHA = 0.05
CLAIM_NAMES = {
    "a": "100 % success at most levels",
    "b": "50-70 % fewer steps than Strombom",
    "c": "~27 % fewer steps than CAD-SHEEP at noise >= 0.9",
    "d": "rest frequency grows with noise",
    "e": "plateau within 3-5 generations",
}


@dataclasses.dataclass(frozen=True)
class Variant:
    """One sweep of the study: a reading of the actuation noise and a step budget."""

    reading: str
    budget: int

    @property
    def name(self) -> str:
        return f"{self.reading}-{self.budget}"

    def config(self, base: SweepConfig) -> SweepConfig:
        model = dataclasses.replace(base.scenario.model, noise_model=self.reading)
        scenario = base.scenario.replace(model=model, max_steps=self.budget)
        return dataclasses.replace(base, scenario=scenario)


def variants(readings: Sequence[str], budget: int, long_budget: int | None) -> list[Variant]:
    """Every reading at ``budget``, then the default reading at ``long_budget`` (if any)."""
    for r in readings:
        if r not in NOISE_MODELS:
            raise ValueError(f"unknown reading {r!r} (known: {', '.join(NOISE_MODELS)})")
    out = [Variant(r, budget) for r in readings]
    if long_budget is not None:
        out.append(Variant("displacement", long_budget))
    if len({v.name for v in out}) != len(out):
        raise ValueError(
            "a variant is repeated (a reading twice, or the long budget equals the budget)"
        )
    return out


# ------------------------------------------------------------------------------ verdicts


def _reduction_test(
    rows: Sequence[dict[str, Any]], base: str, levels: Sequence[float]
) -> tuple[float, float | None, int]:
    """Mean over runs of ``1 - run mean steps / base's mean steps`` at the run's level, the
    two-sided one-sample t-test p of those reductions, and the number of runs."""
    base_mean: dict[float, float] = {}
    for lv in levels:
        steps = [float(r["steps"]) for r in rows if r["policy"] == base and r["noise"] == lv]
        if steps:
            base_mean[lv] = statistics.fmean(steps)
    by_run: dict[tuple[float, Any], list[float]] = {}
    for r in rows:
        if r["policy"] == "nn" and r["noise"] in base_mean:
            by_run.setdefault((r["noise"], r["run"]), []).append(float(r["steps"]))
    red = [1.0 - statistics.fmean(s) / base_mean[lv] for (lv, _), s in sorted(by_run.items())]
    if not red:
        return math.nan, None, 0
    if len(red) < 2 or len(set(red)) == 1:
        return statistics.fmean(red), None, len(red)
    return statistics.fmean(red), float(sps.ttest_1samp(red, 0.0).pvalue), len(red)


def _steps_verdict(reduction: float, p: float | None, holds_at: float) -> str:
    if p is not None and p < ALPHA and reduction > 0:
        return "holds" if reduction >= holds_at else "partly"
    return "does not"


def verdicts(
    claims: dict[str, Any], rows: Sequence[dict[str, Any]], runs: int
) -> list[dict[str, Any]]:
    """One row per claim (a)-(e) of a finished sweep: claim, verdict, statistic, p_value,
    runs (networks the verdict rests on); the rules are the module docstring's."""
    out = []
    a = claims["a_success"]
    share = a["levels_nn_ge_95pct"] / a["n_levels"]
    verdict = "holds" if share > 0.5 else "partly" if share > 0 else "does not"
    out.append(("a", verdict, share, None, runs * a["n_levels"]))

    levels = sorted({float(r["noise"]) for r in rows})
    red, p, n = _reduction_test(rows, "strombom", levels)
    out.append(("b", _steps_verdict(red, p, 0.40), red, p, n))
    high = [lv for lv in levels if lv >= 0.9 - 1e-9]
    red, p, n = _reduction_test(rows, "cadsheep", high)
    out.append(("c", _steps_verdict(red, p, 0.17) if n else "untested", red, p, n))

    d = claims["d_rest_frequency"]
    rho, p_rho = d.get("spearman_rho"), d.get("spearman_p")
    hi_lo = (d.get("lowest_vs_highest") or {}).get("test_runs") or {}
    rests_more = hi_lo.get("p") is not None and hi_lo["p"] < ALPHA
    hi_mean = d["per_level_mean_rest"].get(str(levels[-1]))
    lo_mean = d["per_level_mean_rest"].get(str(levels[0]))
    if rho is not None and rho > 0 and p_rho is not None and p_rho < ALPHA:
        verdict = "holds"
    elif rho is not None and rho > 0 and rests_more and (hi_mean or 0) > (lo_mean or 0):
        verdict = "partly"
    else:
        verdict = "does not"
    out.append(("d", verdict, rho, p_rho, d["n_networks"]))

    e = claims["e_plateau"]
    median = e["median_plateau_generation"]
    p_e = ((e.get("pooled") or {}).get("gen5_vs_last") or {}).get("p")
    if median is None or median > 5:
        verdict = "does not"
    elif p_e is not None and p_e < ALPHA:
        verdict = "partly"
    else:
        verdict = "holds"
    out.append(
        ("e", verdict, median, p_e, sum(len(lv["plateau_generations"]) for lv in e["levels"]))
    )
    return [
        {"claim": c, "verdict": v, "statistic": s, "p_value": pv, "runs": k}
        for c, v, s, pv, k in out
    ]


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def claims_csv(rows: Sequence[dict[str, Any]]) -> str:
    """``claims.csv``'s text (the sweep's CSV cells)."""
    return csv_text(rows, CLAIMS_COLUMNS)


def table_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """One row per claim, one column per variant: ``verdict (statistic, p)``."""
    names = list(dict.fromkeys(f"{r['reading']}, {r['budget']} steps" for r in rows))
    cell: dict[tuple[str, str], str] = {}
    for r in rows:
        stat = "" if _missing(r["statistic"]) else f"{r['statistic']:.2f}"
        p = "" if _missing(r["p_value"]) else f", p = {r['p_value']:.2g}"
        cell[(r["claim"], f"{r['reading']}, {r['budget']} steps")] = f"{r['verdict']} ({stat}{p})"
    lines = ["| claim | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for c, text in CLAIM_NAMES.items():
        lines.append(f"| ({c}) {text} | " + " | ".join(cell.get((c, n), "") for n in names) + " |")
    return "\n".join(lines) + "\n"


def run_sensitivity(
    base: SweepConfig,
    out: Path,
    study: Sequence[Variant],
    *,
    run: Callable[[SweepConfig, Path], Any],
    log: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Run (or resume, through ``run``) each variant's sweep in ``out/<variant>``, then write
    ``out/claims.csv``, ``out/claims.md`` and ``out/sensitivity.json``; returns the rows."""
    log = log or (lambda line: print(line, flush=True))
    rows: list[dict[str, Any]] = []
    seconds: dict[str, float] = {}
    for i, v in enumerate(study, 1):
        log(
            f"sensitivity {i}/{len(study)}: reading {v.reading}, {v.budget} steps -> {out / v.name}"
        )
        outcome = run(v.config(base), out / v.name)
        seconds[v.name] = round(outcome.seconds, 1)
        for r in verdicts(outcome.claims, outcome.rows, base.runs):
            rows.append({"reading": v.reading, "budget": v.budget, **r})
    write_text_atomic(out / "claims.csv", claims_csv(rows))
    write_text_atomic(out / "claims.md", table_markdown(rows))
    meta = {
        "variants": [v.name for v in study],
        "runs_per_level": base.runs,
        "levels": list(base.levels),
        "wall_seconds": seconds,
        "total_wall_seconds": round(sum(seconds.values()), 1),
    }
    write_text_atomic(out / "sensitivity.json", json.dumps(meta, indent=1, allow_nan=False) + "\n")
    log(
        f"sensitivity done: {len(study)} sweeps in {meta['total_wall_seconds']:.0f} s; "
        f"wrote {out}/claims.csv"
    )
    return rows


def folder_verdicts(folder: Path) -> list[dict[str, Any]]:
    """The claims.csv rows of a finished sweep folder: its ``claims.json``,
    ``results.csv`` and ``sweep.json``, and the reading and budget recorded in the networks
    it shipped (``best/``; ``jobs/`` is not kept with a study).  ValueError or OSError
    when something is missing."""
    from policies.policy_file import read_policy_file

    claims = json.loads((folder / "claims.json").read_text())
    with (folder / "results.csv").open() as f:
        rows: list[dict[str, Any]] = list(csv.DictReader(f))
    for r in rows:
        r["noise"] = float(r["noise"])
    runs = json.loads((folder / "sweep.json").read_text())["config"]["runs"]
    shipped = sorted((folder / "best").glob("*noise-*.pt"))
    if not shipped:
        raise ValueError("no best/*noise-*.pt to read the sweep's reading and budget from")
    _, meta = read_policy_file(shipped[0])
    variant = {"reading": meta["noise"]["model"], "budget": meta["scenario"]["max_steps"]}
    return [{**variant, **r} for r in verdicts(claims, rows, runs)]
