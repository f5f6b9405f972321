"""Record a fixed set of seeded outputs into a folder, so that a restructuring can be shown to
change nothing: run it before and after, then ``python tools/same_outputs.py BEFORE AFTER``.

    python tools/record_outputs.py OUT [--quick]

What it writes (every one seeded; together about two minutes on 2 cores, ``--quick`` drops
the sweep and the evolve run):

* ``episode-*.json``: ``shepherd2d episode --json`` under Strombom, CAD-SHEEP, the shipped
  network and PPO actor, two dogs, perception noise, the ``wall_gap`` route and a
  dropped obstacle (``rocks``);
* ``trace.npz``: ``--trace`` of a noisy episode; ``render.gif``: a short rendered episode;
* ``lookahead.json``: an episode under the lookahead oracle (snapshots and restores);
* ``branch.npz``: a snapshot of a running world restored into other slots (one state
  branched three ways) and run on, positions and counters after;
* ``env.npz``: the Gymnasium env, the vector env and the PettingZoo env stepped under
  seeded random actions;
* ``evolve/``: a two-generation ``python -m evolve`` run; ``sweep/``: ``evolve.sweep --quick``.

Exit status 0 when every command ran, 1 when one failed (its stderr is printed), 2 on bad
arguments.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

PY = sys.executable
ROOT = Path(__file__).resolve().parent.parent

EPISODES: dict[str, list[str]] = {
    "strombom": ["--policy", "strombom", "--noise", "0.6", "--episodes", "4", "--max-steps", "800"],
    "cadsheep": ["--policy", "cadsheep", "--noise", "1.0", "--episodes", "3", "--max-steps", "600"],
    "nn": ["--policy", "nn:0.5", "--noise", "0.5", "--episodes", "3", "--max-steps", "600"],
    "ppo": ["--policy", "sb3:policies/trained/ppo-noise-0.5.pt", "--noise", "0.5",
            "--episodes", "2", "--max-steps", "400"],
    "dogs": ["--policy", "coordinated", "--dogs", "2", "--sheep", "40", "--episodes", "2",
             "--max-steps", "500"],
    "perception": ["--policy", "strombom", "--noise", "0.5", "--perception-noise", "0.3",
                   "--episodes", "3", "--max-steps", "500"],
    "wall_gap": ["--scenario", "wall_gap", "--policy", "strombom", "--episodes", "2",
                 "--max-steps", "700"],
    "rocks": ["--scenario", "rocks", "--policy", "cadsheep", "--noise", "0.3",
              "--episodes", "2", "--max-steps", "700"],
    "heading": ["--policy", "strombom", "--noise", "0.5", "--noise-model", "heading",
                "--episodes", "2", "--max-steps", "500"],
}  # fmt: skip

BRANCH = """
import sys
import numpy as np
from shepherd2d import Scenario, World
from shepherd2d.scenario import load_scenario
from policies import get_policy

scenario = load_scenario("rocks").replace(actuation_noise=0.7)
world = World(scenario, [11, 12, 13, 14])
policy = get_policy("strombom")
for _ in range(120):
    world.step(policy(world.observe()))
snap = world.snapshot([1])
world.restore(snap, into=[0, 2, 3])
for _ in range(150):
    world.step(policy(world.observe()))
np.savez(sys.argv[1], pos=world.pos, steps=world.steps, success=world.success,
         counts=world.counts, path=world.path, rng=world.rng)
"""

ENVS = """
import sys
import gymnasium as gym
import numpy as np
import shepherd2d

out = {}
env = gym.make("Shepherd2D-v0", noise=0.6, n_sheep=15, max_steps=200)
obs, _ = env.reset(seed=5)
env.action_space.seed(5)
rows = []
for _ in range(200):
    obs, reward, term, trunc, _ = env.step(env.action_space.sample())
    rows.append([*obs, reward, term, trunc])
    if term or trunc:
        obs, _ = env.reset()
out["single"] = np.array(rows, dtype=float)
envs = gym.make_vec("Shepherd2D-v0", num_envs=6, vectorization_mode="vector_entry_point",
                    noise=0.4, max_steps=120)
obs, _ = envs.reset(seed=3)
rng = np.random.default_rng(3)
rows = []
for _ in range(150):
    obs, reward, term, trunc, _ = envs.step(rng.integers(0, 3, 6))
    rows.append(np.concatenate([obs.ravel(), reward, term, trunc]))
out["vector"] = np.array(rows, dtype=float)
penv = shepherd2d.parallel_env(n_dogs=2, n_sheep=30, max_steps=150)
obs, _ = penv.reset(seed=9)
rows = []
while penv.agents:
    actions = {a: int(rng.integers(0, 3)) for a in penv.agents}
    obs, rewards, terms, truncs, _ = penv.step(actions)
    rows.append(np.concatenate([np.ravel([obs[a] for a in sorted(obs)]),
                                [rewards[a] for a in sorted(rewards)]]))
out["parallel"] = np.array(rows, dtype=float)
np.savez(sys.argv[1], **out)
"""


def _run(cmd: list[str], stdout: Path | None = None) -> bool:
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", MPLBACKEND="Agg")
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"record_outputs: {' '.join(cmd)} failed ({proc.returncode}):", file=sys.stderr)
        print(proc.stderr[-3000:], file=sys.stderr)
        return False
    if stdout is not None:
        stdout.write_text(proc.stdout)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="folder to write (must not exist yet)")
    parser.add_argument("--quick", action="store_true", help="leave out the sweep and evolve")
    args = parser.parse_args(argv)
    try:
        args.out.mkdir(parents=True)
    except OSError as exc:
        print(f"record_outputs: {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    out = args.out.resolve()
    ok = True
    for name, extra in EPISODES.items():
        cmd = [PY, "-m", "shepherd2d", "episode", "--json", "--no-progress", *extra]
        ok &= _run(cmd, out / f"episode-{name}.json")
    ok &= _run(
        [PY, "-m", "shepherd2d", "episode", "--noise", "0.8", "--max-steps", "300",
         "--seed", "7", "--no-progress", "--trace", str(out / "trace.npz")],
        out / "trace.txt",
    )  # fmt: skip
    ok &= _run(
        [PY, "-m", "shepherd2d", "render", "--policy", "cadsheep", "--noise", "0.5",
         "--max-steps", "60", "--seed", "3", "--out", str(out / "render.gif")]
    )  # fmt: skip
    ok &= _run(
        [PY, "-m", "shepherd2d", "episode", "--json", "--no-progress", "--policy",
         "lookahead:horizon=40,every=10", "--noise", "0.5", "--episodes", "2",
         "--max-steps", "200"],
        out / "lookahead.json",
    )  # fmt: skip
    ok &= _run([PY, "-c", BRANCH, str(out / "branch.npz")])
    ok &= _run([PY, "-c", ENVS, str(out / "env.npz")])
    if not args.quick:
        ok &= _run(
            [PY, "-m", "evolve", "--noise", "0.6", "--generations", "2", "--population", "6",
             "--episodes-per-eval", "2", "--validation-episodes", "4", "--heldout", "4",
             "--max-steps", "600", "--no-video", "--no-progress", "--out", str(out / "evolve")]
        )  # fmt: skip
        ok &= _run(
            [PY, "-m", "evolve.sweep", "--quick", "--no-figures", "--workers", "2",
             "--out", str(out / "sweep")]
        )  # fmt: skip
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
