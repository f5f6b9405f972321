"""The whole benchmark in one run (``python -m shepherd2d bench``): every section, in
the report's order, so that its ratios are measured side by side."""

from __future__ import annotations

import platform
from typing import Any

from ... import physics
from ...scenario import debie2021
from .arena import arena_rates, cost_per_env_step
from .build import build_costs
from .lookahead import lookahead_costs
from .obstacles import obstacle_costs
from .rendering import bench_render, bench_render_large
from .scaling import SCALING_SIZES, scaling, scaling_ratio
from .snapshots import snapshot_costs
from .stages import breakdown, floor_section
from .timing import BATCH, compile_kernels
from .vector import VECTOR_K, team_costs, vector_env_costs


def machine() -> str:
    """The machine and Python the figures were measured on."""
    return f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}"


def run_bench(*, quick: bool = False) -> dict[str, Any]:
    """All figures in one run (``quick`` shortens every measurement)."""
    steps = 200 if quick else 1000
    repeats = 2 if quick else 3
    paper = debie2021()
    compile_kernels()
    report: dict[str, Any] = {
        "machine": machine(),
        "physics_io": physics.io_path(),
        "paper_arena_n20": arena_rates(paper, steps, repeats),
        "breakdown_n20_batched_us_per_env_step": breakdown(paper, BATCH, steps // 4),
        "cost_per_env_step_us": cost_per_env_step(paper, steps, repeats),
    }
    report["snapshots"] = snapshot_costs(paper, steps // 5, repeats)
    report["lookahead"] = lookahead_costs(paper, 20 if quick else 100, repeats)
    report["floor"] = floor_section(steps // 2, repeats)
    report["scaling"] = scaling(SCALING_SIZES, 20 if quick else 60)
    report["scaling_ratio_10000_vs_500"] = scaling_ratio(report["scaling"])
    report["obstacles"] = obstacle_costs(steps, repeats)
    report["build"] = build_costs(quick=quick, repeats=repeats)
    report["vector_env"] = vector_env_costs(VECTOR_K, 60 if quick else 300, repeats)
    report["teams"] = team_costs(steps // 5, repeats)
    report["render"] = bench_render(quick=quick)
    report["render_10000"] = bench_render_large(quick=quick)
    return report


def run_vector(*, quick: bool = False) -> dict[str, Any]:
    """``bench --vector``: the vector env and the team costs alone."""
    repeats = 2 if quick else 5
    return {
        "vector_env": vector_env_costs(VECTOR_K, 60 if quick else 300, repeats),
        "teams": team_costs(40 if quick else 200, repeats),
    }
