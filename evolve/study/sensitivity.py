"""The paper's claims under each open reading: ``python -m evolve.sweep --sensitivity``.

The same sweep (:func:`evolve.study.sweep.run_sweep`, the selection protocol and all) is run once
per *variant*: each actuation-noise reading of Eqs. 15-16 at the scenario's step budget,
and the default reading again under a longer budget.  Each variant is an ordinary sweep in
its own sub-folder (``<out>/<reading>-<budget>/``), so it resumes like one; afterwards every
claim of every variant gets a verdict in ``<out>/claims.csv``.

The study's definition (the budget, the readings and the long budget) is recorded in
``<out>/sensitivity.json`` when the study starts; ``--resume`` continues only the study
recorded there (:func:`check_study_folder`): another definition is refused naming the
option that differs, so the folder's ``claims.csv`` never mixes two studies.  A folder
of a study begun before definitions were recorded, with no ``sensitivity.json``, cannot
be checked and is refused too; one with the ``variants`` list of a finished study is
compared by that list.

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
import io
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


STUDY_FLAGS = {"budget": "--max-steps", "readings": "--readings", "long_budget": "--long-budget"}
"""The fields of a study's definition and the options that set them."""


def study_record(study: Sequence[Variant]) -> dict[str, Any]:
    """A study's definition as ``sensitivity.json`` records it: the step budget, the
    readings run at it (in order) and the long budget (None: not run)."""
    budget = study[0].budget
    longer = [v.budget for v in study if v.budget != budget]
    return {
        "budget": budget,
        "readings": [v.reading for v in study if v.budget == budget],
        "long_budget": longer[0] if longer else None,
    }


def _shown(key: str, value: Any) -> str:
    if key == "readings" and isinstance(value, list):
        return ",".join(map(str, value))
    if key == "long_budget" and value is None:
        return "0 (none)"
    return "(absent)" if value is None else str(value)


def check_study_folder(
    out: Path, study: Sequence[Variant], *, resume: bool, overwrite: bool
) -> None:
    """ValueError (one line) unless ``study`` may write into ``out``: with ``resume``, the
    study recorded in ``out/sensitivity.json`` must be ``study`` (the differing option is
    named); without ``resume`` or ``overwrite``, ``out`` must hold no study.  Reads only."""
    path = out / "sensitivity.json"
    if not resume:
        held = [n for n in ("sensitivity.json", "claims.csv") if (out / n).exists()]
        if held and not overwrite:
            raise ValueError(
                f"--out {out}: already holds a sensitivity study ({held[0]}); continue it "
                "with --resume, redo it with --overwrite, or choose another --out"
            )
        return
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(
            f"--resume: {path} is missing, so it cannot be checked that this is the study "
            f"begun in {out}; start it again with --overwrite, or choose another --out"
        ) from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"--resume: {path}: cannot read it ({exc})") from None
    recorded = data.get("study") if isinstance(data, dict) else None
    names = [v.name for v in study]
    if isinstance(recorded, dict):
        given = study_record(study)
        for key, flag in STUDY_FLAGS.items():
            if recorded.get(key) != given[key]:
                raise ValueError(
                    f"--resume: {flag}: the study in {out} was begun with {flag} "
                    f"{_shown(key, recorded.get(key))}, this command gives "
                    f"{_shown(key, given[key])} (resume with the same options, or use "
                    "--overwrite or another --out)"
                )
    elif isinstance(data, dict) and isinstance(data.get("variants"), list):
        if data["variants"] != names:  # a study finished before definitions were recorded
            raise ValueError(
                f"--resume: --readings/--long-budget: the study in {out} has the sweeps "
                f"{','.join(map(str, data['variants']))}, this command gives "
                f"{','.join(names)} (resume with the same options, or use --overwrite or "
                "another --out)"
            )
    else:
        raise ValueError(
            f"--resume: {path} records no study definition, so it cannot be checked that "
            f"this is the study begun in {out}; use --overwrite or another --out"
        )


def run_sensitivity(
    base: SweepConfig,
    out: Path,
    study: Sequence[Variant],
    *,
    run: Callable[[SweepConfig, Path], Any],
    log: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Run (or resume, through ``run``) each variant's sweep in ``out/<variant>``, then write
    ``out/claims.csv``, ``out/claims.md`` and ``out/sensitivity.json``; returns the rows.

    ``sensitivity.json`` is first written before any sweep runs, with the study's
    definition (:func:`study_record`), which a resume is checked against
    (:func:`check_study_folder`)."""
    log = log or (lambda line: print(line, flush=True))
    meta: dict[str, Any] = {
        "study": study_record(study),
        "variants": [v.name for v in study],
        "runs_per_level": base.runs,
        "levels": list(base.levels),
    }
    write_text_atomic(out / "sensitivity.json", json.dumps(meta, indent=1, allow_nan=False) + "\n")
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
    meta["wall_seconds"] = seconds
    meta["total_wall_seconds"] = round(sum(seconds.values()), 1)
    write_text_atomic(out / "sensitivity.json", json.dumps(meta, indent=1, allow_nan=False) + "\n")
    log(
        f"sensitivity done: {len(study)} sweeps in {meta['total_wall_seconds']:.0f} s; "
        f"wrote {out}/claims.csv"
    )
    return rows


class SweepReadError(ValueError):
    """A sweep folder's files cannot be read as a finished sweep; one line naming the file."""


def read_text_file(path: Path) -> str:
    """The text of ``path``; :class:`SweepReadError` (one line) if it is missing, a folder,
    unreadable or not text."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepReadError(f"{path}: missing") from None
    except IsADirectoryError:
        raise SweepReadError(f"{path}: a folder, not a file") from None
    except UnicodeDecodeError:
        raise SweepReadError(f"{path}: not text (binary data)") from None
    except OSError as exc:
        raise SweepReadError(f"{path}: cannot read it ({exc.strerror or exc})") from None


def read_json_object(path: Path) -> dict[str, Any]:
    """The JSON object in ``path`` (:class:`SweepReadError` otherwise)."""
    text = read_text_file(path)
    try:
        data = json.loads(text)
    except (ValueError, RecursionError):
        raise SweepReadError(f"{path}: not JSON") from None
    if not isinstance(data, dict):
        raise SweepReadError(f"{path}: not a JSON object")
    return data


def read_csv_rows(
    path: Path, columns: Sequence[str], numbers: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """The rows of a CSV file with at least ``columns``, the ``numbers`` columns read as
    finite floats; :class:`SweepReadError` naming the file (and line) for an empty or
    truncated file, a missing column, or a cell that is not a number."""
    text = read_text_file(path)
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = reader.fieldnames
        if not header:
            raise SweepReadError(f"{path}: empty (no header line)")
        missing = [c for c in columns if c not in header]
        if missing:
            raise SweepReadError(f"{path}: no column {missing[0]!r}")
        rows: list[dict[str, Any]] = []
        for row in reader:
            line = reader.line_num
            for c in columns:
                if row.get(c) is None:
                    raise SweepReadError(f"{path}: line {line}: truncated (no {c!r})")
            for c in numbers:
                try:
                    value = float(row[c])
                except ValueError:
                    raise SweepReadError(
                        f"{path}: line {line}: {c} {row[c]!r} is not a number"
                    ) from None
                if not math.isfinite(value):
                    raise SweepReadError(f"{path}: line {line}: {c} {row[c]!r} is not finite")
                row[c] = value
            rows.append(row)
    except csv.Error as exc:
        raise SweepReadError(f"{path}: not CSV ({exc})") from None
    if not rows:
        raise SweepReadError(f"{path}: no rows (the sweep did not finish?)")
    return rows


RESULTS_NEEDED = ("policy", "noise", "run", "steps")
"""The columns of a sweep's ``results.csv`` the verdicts read."""


def folder_verdicts(folder: Path) -> list[dict[str, Any]]:
    """The claims.csv rows of a finished sweep folder: its ``claims.json``,
    ``results.csv`` and ``sweep.json``, and the reading and budget recorded in the networks
    it shipped (``best/``; ``jobs/`` is not kept with a study).  Everything is read and
    checked before any verdict: :class:`SweepReadError` (one line naming the file) when
    something is missing or malformed."""
    from policies import PolicyError
    from policies.policy_file import read_policy_file

    if not folder.is_dir():
        raise SweepReadError(f"{folder}: not a folder")
    claims = read_json_object(folder / "claims.json")
    for key in ("a_success", "d_rest_frequency", "e_plateau"):
        if not isinstance(claims.get(key), dict):
            raise SweepReadError(f"{folder / 'claims.json'}: no {key!r} object")
    rows = read_csv_rows(folder / "results.csv", RESULTS_NEEDED, numbers=("noise", "steps"))
    settings = read_json_object(folder / "sweep.json")
    config = settings.get("config")
    runs = config.get("runs") if isinstance(config, dict) else None
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise SweepReadError(f"{folder / 'sweep.json'}: no config.runs (a whole number >= 1)")
    best = folder / "best"
    shipped = sorted(best.glob("*noise-*.pt")) if best.is_dir() else []
    if not shipped:
        raise SweepReadError(f"{best}: no *noise-*.pt to read the sweep's reading and budget from")
    try:
        _, meta = read_policy_file(shipped[0])
    except PolicyError as exc:
        raise SweepReadError(str(exc)) from None
    try:
        variant = {"reading": meta["noise"]["model"], "budget": meta["scenario"]["max_steps"]}
    except (KeyError, TypeError):
        raise SweepReadError(
            f"{shipped[0]}: its metadata records no noise.model and scenario.max_steps"
        ) from None
    try:
        found = verdicts(claims, rows, runs)
    except (KeyError, TypeError, IndexError, ValueError, ZeroDivisionError, AttributeError) as exc:
        raise SweepReadError(
            f"{folder / 'claims.json'}: does not hold the claims' figures "
            f"({type(exc).__name__}: {exc})"
        ) from None
    return [{**variant, **r} for r in found]
