"""Simulation speed, measured side by side in one run (``python -m shepherd2d bench``).

Figures: env-steps per second (one env-step = one episode advanced by one step,
policy and physics included) for the paper arena single-episode and batched; the
cost per env-step for growing flocks; a breakdown of one batched step into the
engine (pymunk steps + bulk I/O), the compiled kernels, and the plain-numpy
reference of the sheep rule; an exact snapshot and restore of one episode against a
batched env-step; the lookahead oracle's cost per env-step against a plain one; the
whole step stage by stage against a bare pymunk loop; obstacles, the cost of building
a world of many, the vector env, teams and drawing.

One module per group of measurements (``arena``, ``stages``, ``snapshots``,
``lookahead``, ``scaling``, ``obstacles``, ``build``, ``vector``, ``rendering``,
``physics_io``, ``spatial_index``), their shared timing helpers (``timing``), the whole
run (``suite``), its text (``report``), its figure (``plot``) and the command's options
(``command``).  The benchmarks read the world only through its public API; stage times
come from :class:`~shepherd2d.world.StageTimes` (``tests/shepherd2d/cli/test_bench.py`` keeps it
so).
"""

from __future__ import annotations

from .command import add_parser, cmd_bench
from .physics_io import compare_io_paths
from .plot import plot_scaling
from .report import format_index_report, format_io_report, format_report
from .spatial_index import compare_spatial_index
from .suite import run_bench, run_vector

__all__ = [
    "add_parser",
    "cmd_bench",
    "compare_io_paths",
    "compare_spatial_index",
    "format_index_report",
    "format_io_report",
    "format_report",
    "plot_scaling",
    "run_bench",
    "run_vector",
]
