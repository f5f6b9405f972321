"""Where a network policy starts collecting, in units of Strombom's f_N.

    python tools/collect_threshold.py policies/trained/noise-*.pt

For each policy file, along the straggler input (furthest sheep -> GCM over the diagonal,
0 ... 0.15 in 3001 steps) at three GCM -> goal distances (0.1, 0.3 and 0.5 of the
diagonal), the first input at which the network's decision changes, over debie2021's
f_N / diagonal (Strombom's rule, as the seeded start, switches at exactly 1.0), and
how many of the grid's points it rests on.  Reads files with the safe loader only.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policies.errors import PolicyError
from policies.mlp import ACTIONS, BatchedMLP
from policies.policy_file import read_policy_file
from shepherd2d.scenario import debie2021

GOAL_DISTANCES = (0.1, 0.3, 0.5)
STRAGGLER = np.linspace(0.0, 0.15, 3001)


def thresholds(params: np.ndarray, f_n: float) -> tuple[list[float | None], int]:
    """The first switch along the straggler input at each goal distance (over ``f_n``,
    None if the decision never changes) and the number of grid points at rest."""
    net = BatchedMLP(params)
    out: list[float | None] = []
    rest = 0
    for goal in GOAL_DISTANCES:
        x = np.stack([np.full_like(STRAGGLER, goal), STRAGGLER], axis=-1)[None]
        decision = net.q_values(x)[0].argmax(axis=-1)
        rest += int((decision == ACTIONS.index("rest")).sum())
        change = np.flatnonzero(decision[1:] != decision[:-1])
        out.append(float(STRAGGLER[change[0] + 1] / f_n) if change.size else None)
    return out, rest


def main(argv: list[str]) -> int:
    """The table on stdout, or one stderr line and exit 2; a reader that leaves early
    (``| head``) ends it quietly with status 0."""
    from evolve.cli.common import run_tool

    return run_tool("collect_threshold", lambda: _main(argv))


def _main(argv: list[str]) -> int:
    if not argv:
        print("collect_threshold: give one or more policy files", file=sys.stderr)
        return 2
    scenario = debie2021()
    f_n = scenario.model.f_n(scenario.n_sheep) / scenario.diagonal
    loaded = []
    for name in argv:  # every file read before anything is printed
        try:
            loaded.append((name, read_policy_file(Path(name))[0]))
        except (PolicyError, OSError) as exc:
            print(f"collect_threshold: {exc}", file=sys.stderr)
            return 2
    print("file," + ",".join(f"goal_{g:g}" for g in GOAL_DISTANCES) + ",rest_points")
    for name, params in loaded:
        switches, rest = thresholds(params, f_n)
        cells = ["" if s is None else f"{s:.2f}" for s in switches]
        print(f"{name},{','.join(cells)},{rest}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
