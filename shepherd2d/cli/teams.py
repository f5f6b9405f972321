"""``python -m shepherd2d teams``: success and steps of several dogs, M x N x policy.

Every cell runs the same seeds, so the cells of one N differ only in the team and the
policy.  Writes the rows as CSV (``--csv``) and a figure of median steps against M, one
panel per N (``--plot``); both are written to a temporary file and renamed.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path
from typing import Any

from ..fileio import OutputError, atomic_path, check_writable_file, write_text_atomic
from ..metrics import summarise
from ..params import Range, shown
from ..scenario import RANGE_OF_ATTR, Scenario, ScenarioError, batch_bytes, body_steps
from .common import (
    UsageError,
    add_scenario_args,
    check_budget,
    episode_count,
    policy_forms,
    policy_load,
    progress_bar,
    scenario_from_args,
    seed_value,
    split_policy_names,
)

COLUMNS = (
    "policy",
    "dogs",
    "sheep",
    "episodes",
    "success_rate",
    "median_steps",
    "mean_steps",
    "median_steps_success",
    "median_bound_steps",
    "efficiency",
)
"""The columns of ``--csv`` and the keys of ``--json`` (the last two added for issue 20:
the median kinematic bound and the herding efficiency of ``shepherd2d.metrics.summarise``)."""


EPILOG = """Each line gives N (the number of sheep), M (the number of dogs), the policy,
the share of successful episodes and the median steps over all episodes. Every
cell runs the same seeds, so the cells of one N differ only in the team and the
policy."""
"""Spells out the short names of the lines ``teams`` prints."""


def add_parser(sub: Any) -> None:
    te = sub.add_parser(
        "teams",
        help="several dogs: success and steps for each team size, flock size and policy",
        description="Run every combination of a team size (dogs M), a flock size (sheep N) "
        "and a policy on the same seeds, and print each one's success and median steps.",
        epilog=EPILOG,
    )
    # --dogs and --sheep are set per cell; cmd_teams refuses them and says why
    add_scenario_args(te, hidden={"--dogs", "--sheep"})
    te.add_argument(
        "--team-sizes", default="1,2,3,4", metavar="M1,M2", help="dogs per team, comma-separated"
    )
    te.add_argument(
        "--flock-sizes",
        default="20,50,150",
        metavar="N1,N2",
        help="sheep per flock, comma-separated",
    )
    te.add_argument(
        "--policies",
        default="strombom,coordinated",
        metavar="A,B",
        help=f"policies, comma-separated, each one of: {policy_forms()}",
    )
    te.add_argument("--episodes", type=episode_count, default=50, help="episodes per cell")
    te.add_argument(
        "--seed", type=seed_value, default=0, help="seed of the first episode, a whole number >= 0"
    )
    te.add_argument(
        "--csv",
        type=Path,
        default=None,
        metavar="FILE.csv",
        help="also write the rows to this CSV file (default: none)",
    )
    te.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="FILE.png",
        help="also draw median steps against M, one panel per N, to this PNG file (default: none)",
    )
    te.add_argument("--json", action="store_true", help="print the rows as one JSON list instead")
    te.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    te.set_defaults(func=cmd_teams)


def _counts(text: str, flag: str, bounds: Range) -> list[int]:
    """A comma list of distinct whole numbers, each within ``bounds`` (the table's range
    of the field the flag sets per cell)."""
    values = []
    for part in text.split(","):
        try:
            value = int(part)
        except ValueError:  # "1e22", "2.5", "", an int of more than 4300 digits
            raise UsageError(
                f"{flag}: every value must be a whole number in {bounds.text}, got {shown(part)}"
            ) from None
        problem = bounds.refusal(value)
        if problem is not None:
            raise UsageError(f"{flag}: every value {problem}")
        values.append(value)
    if len(set(values)) != len(values):
        raise UsageError(f"{flag}: repeated value in {shown(text)}")
    return values


def grid(
    base: Scenario, flocks: list[int], teams: list[int], max_steps: int | None
) -> list[tuple[int, int, Scenario]]:
    """Every cell's scenario (N, M, scenario), each built and validated before any runs;
    a cell that cannot be is a :class:`UsageError` naming the flag and value that asked
    for it.  An explicit ``--max-steps`` wins over a budget the flock size would derive
    (strombom2014's 630 + 20 N)."""
    cells = []
    for n in flocks:
        try:
            sized = base.for_flock(n)
            if max_steps is not None:
                sized = sized.replace(max_steps=max_steps)
        except ScenarioError as exc:
            raise UsageError(f"--flock-sizes {n}: {exc.field}: {exc.message}") from None
        for m in teams:
            try:
                cells.append((n, m, sized.with_dogs(m)))
            except ScenarioError as exc:
                raise UsageError(
                    f"--team-sizes {m} (with --flock-sizes {n}): {exc.field}: {exc.message}"
                ) from None
    return cells


def cmd_teams(args: argparse.Namespace) -> int:
    from policies import get_policy

    from ..runner import run_episodes

    if args.dogs is not None or args.sheep is not None:
        raise UsageError("--dogs/--sheep: teams sets them per cell (--team-sizes, --flock-sizes)")
    for path, suffix, flag in ((args.csv, ".csv", "--csv"), (args.plot, ".png", "--plot")):
        if path is not None:
            if path.suffix != suffix:
                raise OutputError(f"{path}: {flag} must name a {suffix} file")
            check_writable_file(path)
    teams = _counts(args.team_sizes, "--team-sizes", RANGE_OF_ATTR["n_dogs"])
    flocks = _counts(args.flock_sizes, "--flock-sizes", RANGE_OF_ATTR["n_sheep"])
    names = split_policy_names(args.policies)
    policies = [get_policy(name) for name in names]  # unknown names fail before any run
    base = scenario_from_args(args)
    cells = grid(base, flocks, teams, args.max_steps)
    k = args.episodes

    def cost(cell: tuple[int, int, Scenario]) -> int:
        return batch_bytes(k, cell[2].n_sheep, cell[2].n_dogs)

    n, m, largest = max(cells, key=cost)
    check_budget(
        (k, largest),
        round(
            sum(
                body_steps(k, sc.max_steps, sc.n_sheep, sc.n_dogs)
                * policy_load(name, policy, k, sc)
                for _, _, sc in cells
                for name, policy in zip(names, policies, strict=True)
            )
        ),
        batch_flags=f"--episodes {k} (with --flock-sizes {n} --team-sizes {m})",
        work_flags=f"--episodes {k} in {len(cells)} cells (--flock-sizes x --team-sizes) "
        f"x {len(names)} --policies {args.policies}",
    )
    seeds = list(range(args.seed, args.seed + args.episodes))
    rows = []
    bar = progress_bar(
        len(teams) * len(flocks) * len(names), enabled=not args.no_progress, desc="teams"
    )
    bar.unit = "cell"
    for n, m, scenario in cells:
        for name, policy in zip(names, policies, strict=True):
            s = summarise(run_episodes(scenario, policy, seeds)[0], scenario.max_steps)
            bar.update(1)
            row = {"policy": name, "dogs": m, "sheep": n, **s}
            rows.append({c: row[c] for c in COLUMNS})
            if not args.json:
                print(
                    f"N={n:>4} M={m} {name:>12}  success {s['success_rate']:>5.0%}  "
                    f"median steps {s['median_steps']:>6.0f}",
                    flush=True,
                )
    bar.close()
    if args.csv is not None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        write_text_atomic(args.csv, buf.getvalue())
    if args.plot is not None:
        _plot(rows, args.plot, f"{base.name}, {args.episodes} episodes per cell")
    if args.json:
        print(json.dumps(rows, indent=1, allow_nan=False))
    return 0


def short_label(policy: str) -> str:
    """``nn:some/folder/dogs-2.pt`` -> ``nn:dogs-2``; other names unchanged."""
    if policy.startswith("nn:") and ("/" in policy or policy.endswith(".pt")):
        return "nn:" + Path(policy.removeprefix("nn:")).stem
    return policy


def _plot(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flocks = list(dict.fromkeys(r["sheep"] for r in rows))
    fig, axes = plt.subplots(1, len(flocks), figsize=(3.4 * len(flocks), 3.2), squeeze=False)
    for ax, n in zip(axes[0], flocks, strict=True):
        for name in dict.fromkeys(r["policy"] for r in rows):
            mine = [r for r in rows if r["sheep"] == n and r["policy"] == name]
            ax.plot(
                [r["dogs"] for r in mine],
                [r["median_steps"] for r in mine],
                "o-",
                label=short_label(name),
            )
        ax.set(title=f"N = {n}", xlabel="dogs M", ylabel="median steps")
        ax.set_xticks(sorted({r["dogs"] for r in rows}))
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
