"""``lookahead``: an oracle that tries each behaviour in a copy of the true world.

**Not a deployable dog.**  It reads the simulator's true state (exact snapshots of the
world it drives, every body's position and velocity, the random streams) and runs the
future ahead of time.  No dog can do that; the policy is an *upper-bound reference* for
selectors built on the three behaviours (drive, collect, rest, with Strombom's targets):
how well a selector that only chooses among them could do if it knew the future for
``horizon`` steps.

How it decides, every ``every`` steps, for each running episode of the world it drives
(handed to it by ``bind(world)``, see :func:`shepherd2d.runner.bind_policy`):

1. the live world's episodes are snapshotted (``World.snapshot``) and restored into a
   scratch world of the same scenario with ``3 x M x K`` slots (K episodes, M dogs; built
   once and reused), one copy per *branch*: for dog ``j`` and behaviour ``b``, dog ``j``
   does ``b`` for the first ``every`` steps and every other dog follows Strombom's rule;
2. after those ``every`` steps every dog of every branch follows the **default**,
   Strombom's rule (collect the furthest perceived sheep while it is beyond f_N of the
   perceived GCM, else drive), for the rest of the ``horizon``;
3. all branches run batched in the scratch world for ``horizon`` steps (or until they
   end), are scored, and each dog takes the behaviour of its best branch for the next
   ``every`` steps (collecting the sheep it perceives as furthest, as ``collect`` does).

**Score** (lower is better, compared lexicographically): a branch in which every sheep
reached the goal region scores ``(0, steps)`` (earlier is better); any other branch
``(1, route + straggler)`` at the end of the horizon, where ``route`` is the route length
of the true GCM to the goal (the straight distance in open ground, round the obstacles
otherwise, ``World.route_goal``) and ``straggler = max(0, max_i |s_i - GCM| - f_N)``, how
far the farthest sheep lies beyond the collect radius f_N (metres both).  Ties go to the
lower behaviour code (drive, collect, rest).

**Several dogs** are decided per dog, each against the default team: dog ``j``'s three
branches vary its own first ``every`` steps while the others follow Strombom's rule (a
best response, not a joint search over the ``3^M`` combinations).  With one dog this is
exactly the three branches of the issue.

**Random numbers.** Restoring copies each episode's random stream, so the branches of an
episode start from the very stream state the live episode has: common random numbers at
the branch point.  The kernels draw a variable count per step (a resting dog draws no
heading noise; a sheep within r_s of a dog draws differently from a grazing one), so
branches whose bodies diverge soon consume the stream out of step; the numbers are common,
their alignment to the same events is not (tested in ``tests/policies/test_lookahead.py``).
Because the branch that repeats the chosen behaviour is bit-for-bit the live future, the
live episode equals replaying the chosen behaviours without any lookahead.

**Cost.** Each decision runs ``3 M K`` episodes for up to ``horizon`` steps, plus a
snapshot and ``3 M`` restores: about ``3 M x horizon / every`` batched env-steps per
env-step of the live world (``python -m shepherd2d bench`` measures it).

The live world is only read: ``snapshot`` changes nothing in it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shepherd2d.observation import COLLECT, DRIVE, Decision, Observation, TrueWorld

from .errors import PolicyError

NAME = "lookahead"

HORIZON_RANGE = (1, 5000)
"""Steps each branch is run ahead (whole numbers)."""
DEFAULT_HORIZON = 300
"""Default ``horizon``."""
MAX_SAMPLES = 16
"""Most independent noise draws per branch (``samples``)."""
DEFAULT_EVERY = 45
"""Default ``every``: steps between two decisions, 1..horizon (also how long the tried
behaviour is held in each branch).  At the default horizon one dog costs 3 x 300 / 45 = 20
batched env-steps per env-step; ``every=20`` (45 of them) chooses a little better
(docs/experiments/learned-dog.md has both, measured) and is the distillation's teacher."""
OPTIONS = ("horizon", "every", "samples")
"""The options of ``lookahead:horizon=H,every=E``."""

ORACLE_NOTE = (
    "reads the simulator's true state: an upper-bound reference for selectors built on "
    "these behaviours, not a deployable dog"
)
"""What every listing of the policy says about it."""


def parse_lookahead(name: str) -> LookaheadPolicy:
    """``lookahead`` or ``lookahead:horizon=H,every=E`` (either option may be left out);
    a one-line :class:`PolicyError` naming the option otherwise."""
    if name == NAME:
        return LookaheadPolicy()
    head, sep, tail = name.partition(":")
    if head != NAME or not sep:
        raise PolicyError(f"policy: {name!r} is not a lookahead policy")
    values: dict[str, int] = {}
    for item in tail.split(","):
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise PolicyError(
                f"policy {name!r}: expected OPTION=VALUE, got {item!r} "
                f"(options: {', '.join(OPTIONS)})"
            )
        if key not in OPTIONS:
            raise PolicyError(
                f"policy {name!r}: unknown option {key!r} (options: {', '.join(OPTIONS)})"
            )
        if key in values:
            raise PolicyError(f"policy {name!r}: option {key!r} given twice")
        text = text.strip()
        if not (text.isascii() and text.isdigit()):
            raise PolicyError(f"policy {name!r}: {key}: expected a whole number, got {text!r}")
        if len(text.lstrip("0")) > len(str(HORIZON_RANGE[1])):  # before int(): any length
            lo, hi = HORIZON_RANGE
            raise PolicyError(f"policy {name[:40]!r}...: {key}: expected {lo}..{hi}")
        values[key] = int(text)
    horizon = values.get("horizon", DEFAULT_HORIZON)
    lo, hi = HORIZON_RANGE
    if not lo <= horizon <= hi:
        raise PolicyError(f"policy {name!r}: horizon: expected {lo}..{hi}, got {horizon}")
    every = values.get("every", min(DEFAULT_EVERY, horizon))
    samples = values.get("samples", 0)
    if not 0 <= samples <= MAX_SAMPLES:
        raise PolicyError(f"policy {name!r}: samples: expected 0..{MAX_SAMPLES}, got {samples}")
    if not 1 <= every <= horizon:
        raise PolicyError(f"policy {name!r}: every: expected 1..horizon ({horizon}), got {every}")
    return LookaheadPolicy(horizon=horizon, every=every, samples=samples)


def _fresh_streams(live: np.ndarray, step: int, draw: int) -> np.ndarray:
    """New random-stream states for the draw ``draw`` of the branches of episodes whose
    live streams are ``live`` at ``step``: SplitMix64's finaliser of a mix of the three, so
    every draw, decision and episode gets its own stream, and the same ones every run."""
    with np.errstate(over="ignore"):
        z = live.astype(np.uint64) ^ np.uint64(0x9E3779B97F4A7C15) * np.uint64(draw + 1)
        z = z + np.uint64(step) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def costs_of(scores: np.ndarray, step: int, horizon: int) -> np.ndarray:
    """Branch scores (..., 2) at ``step`` as estimated costs-to-go in steps: a branch that
    pens the flock costs the steps it takes from ``step``; one that does not, the whole
    ``horizon`` plus what it leaves to do, the GCM's route and the straggler's excess in
    metres (a flock walks about a metre a step): every success costs less than every
    failure, in the scores' own order."""
    success = scores[..., 0] == 0.0
    return np.where(success, scores[..., 1] - step, horizon + scores[..., 1])


def strombom_behaviour(obs: Observation) -> np.ndarray:
    """Strombom's rule, the branches' default: collect while the furthest perceived sheep
    is beyond f_N of the perceived GCM, else drive ((K, M) codes)."""
    return np.where(obs.d_far_gcm > obs.f_n, COLLECT, DRIVE).astype(np.int64)


class LookaheadPolicy:
    """The lookahead oracle (see the module docstring): every ``every`` steps, each dog
    tries drive, collect and rest in copies of the true world for ``horizon`` steps and
    keeps the best.  It reads the true state: an upper-bound reference, not a deployable
    dog.  ``bind(world)`` must come before the first call (the runners do it)."""

    def __init__(
        self,
        *,
        horizon: int = DEFAULT_HORIZON,
        every: int = DEFAULT_EVERY,
        continuation: Any = None,
        samples: int = 0,
    ) -> None:
        lo, hi = HORIZON_RANGE
        if not (isinstance(horizon, int) and lo <= horizon <= hi):
            raise PolicyError(f"lookahead: horizon: expected {lo}..{hi}, got {horizon!r}")
        if not (isinstance(every, int) and 1 <= every <= horizon):
            raise PolicyError(f"lookahead: every: expected 1..horizon ({horizon}), got {every!r}")
        if isinstance(samples, bool) or not isinstance(samples, int):
            raise PolicyError(f"lookahead: samples: expected 0..{MAX_SAMPLES}, got {samples!r}")
        if not 0 <= samples <= MAX_SAMPLES:
            raise PolicyError(f"lookahead: samples: expected 0..{MAX_SAMPLES}, got {samples!r}")
        self.horizon = horizon
        self.every = every
        self.samples = samples
        """0: each branch runs on the live episode's own random stream (it knows the
        future's noise: clairvoyant, the upper bound); n >= 1: each branch runs n times on
        fresh streams and is scored by its mean estimated cost-to-go (it knows the state,
        not the noise to come)."""
        self.continuation = continuation
        """What every dog of a branch does after its first ``every`` steps: a policy
        (observation -> Decision) run on the scratch world; None: Strombom's rule, the
        oracle's default.  :mod:`evolve.core.distill` hands it the network being trained,
        so that a label says what is best given how that network goes on."""
        self.name = f"{NAME}:horizon={horizon},every={every}" + (
            f",samples={samples}" if samples else ""
        )
        self._world: TrueWorld | None = None
        self._scratch: TrueWorld | None = None
        self._plan: np.ndarray | None = None
        self._next = 0
        self._planned_at = 0
        """The step the plan was made at, and how many restores the world had then: a
        world put back to another step, or restored at all, needs a new plan."""
        self._restores_seen = 0
        self._in_scratch: np.ndarray | None = None
        self.decisions = 0
        """Decisions taken since the last ``bind`` (each one a batched lookahead)."""
        self.scratch_steps = 0
        """Batched steps the scratch world ran since the last ``bind``."""

    # ------------------------------------------------------------------ binding

    def cost(self, n_episodes: int, n_dogs: int) -> tuple[int, float]:
        """What driving ``n_episodes`` episodes of ``n_dogs`` dogs costs beyond them: the
        episodes of its scratch world (3 M K) and how many batched env-steps it runs per
        env-step of the live world (3 M x horizon / every), so that a command can check
        its memory and work before it starts (:func:`policies.policy_cost`)."""
        branches = 3 * n_dogs * max(1, self.samples)
        return branches * n_episodes, branches * self.horizon / self.every

    def bind(self, world: TrueWorld) -> None:
        """Drive ``world`` from now on (the previous world's plan is dropped).  The scratch
        world is kept when it fits the new one (same scenario up to noise, same counts).
        A :class:`PolicyError` where the installed pymunk cannot snapshot a world, or
        where the scratch world would be larger than a batch may be (checked before it is
        built)."""
        try:
            world.snapshot([0])
        except RuntimeError as exc:  # SnapshotUnsupportedError: no exact snapshots here
            raise PolicyError(f"lookahead: needs exact world snapshots: {exc}") from None

        self._world = world
        self._plan = None
        self._next = world.t
        self._in_scratch = None
        self.decisions = 0
        self.scratch_steps = 0
        slots = 3 * world.n_dogs * world.n_episodes * max(1, self.samples)
        scratch = self._scratch
        if scratch is None or not self._fits(scratch, world, slots):
            # Every slot is overwritten by a restore before it is run.  A world refuses a
            # batch larger than one may be before it takes any memory.
            try:
                self._scratch = world.blank(slots)
            except ValueError as exc:
                raise PolicyError(
                    f"lookahead: its scratch world (3 x {world.n_dogs} dogs x "
                    f"{world.n_episodes} episodes): {str(exc).removeprefix('seeds: ')}; run "
                    "fewer episodes or dogs at once"
                ) from None

    @staticmethod
    def _fits(scratch: TrueWorld, world: TrueWorld, slots: int) -> bool:
        same = scratch.scenario.replace(actuation_noise=0.0, perception_noise=0.0) == (
            world.scenario.replace(actuation_noise=0.0, perception_noise=0.0)
        )
        return same and scratch.n_episodes == slots

    def __getstate__(self) -> dict[str, Any]:
        """Pickled unbound (the worlds are rebuilt where it is used)."""
        state = dict(self.__dict__)
        state.update(
            _world=None, _scratch=None, _plan=None, _in_scratch=None, _next=0, _planned_at=0,
            _restores_seen=0,
        )  # fmt: skip
        return state

    # ------------------------------------------------------------------ deciding

    def __call__(self, obs: Observation) -> Decision:
        world = self._world
        if world is None or obs is not world.last_observation:
            raise RuntimeError(
                "lookahead: call bind(world) with the world this observation is of "
                "(shepherd2d.runner.bind_policy; run_world does it)"
            )
        stale = (
            self._plan is None
            or obs.step >= self._next
            or obs.step < self._planned_at
            or world.restores != self._restores_seen
        )
        if stale:
            self._plan = self.decide(obs)
            self._next = obs.step + self.every
            self._planned_at, self._restores_seen = obs.step, world.restores
        return Decision(behaviour=self._plan.copy(), collect_index=obs.furthest)

    def decide(self, obs: Observation) -> np.ndarray:
        """The behaviour each dog of each episode takes for the next ``every`` steps
        ((K, M) codes; drive for episodes that have ended)."""
        costs = self.branch_costs(obs)  # (K, M, 3)
        k, m = costs.shape[:2]
        plan = np.full((k, m), DRIVE, dtype=np.int64)
        running = np.flatnonzero(obs.active)
        plan[running] = np.argmin(costs[running], axis=-1)  # ties: the lower code
        self.decisions += 1
        return plan

    def branch_costs(self, obs: Observation) -> np.ndarray:
        """(K, M, 3) each branch's estimated cost-to-go in steps (NaN for episodes that
        have ended): a branch that pens the flock costs the steps it takes; one that does
        not, the whole horizon plus what it leaves to do, the GCM's route to the goal and
        the straggler's excess over f_N in metres (a flock walks about a metre a step), so
        that every success costs less than every failure and the order is the scores'
        (:meth:`branch_scores`); with ``samples`` the mean over the noise draws."""
        return costs_of(self._run_branches(obs), obs.step, self.horizon).mean(axis=0)

    def branch_scores(self, obs: Observation) -> np.ndarray:
        """(K, M, 3, 2) the score of every branch (episode, dog, behaviour): ``(0, steps)``
        for a branch that succeeded, ``(1, route + straggler)`` otherwise (NaN rows for
        episodes that have ended); with ``samples``, the first draw's."""
        return self._run_branches(obs)[0]

    def _run_branches(self, obs: Observation) -> np.ndarray:
        """(S, K, M, 3, 2) the scores of every branch of every draw (S = max(1, samples))."""
        world, scratch = self._world, self._scratch
        k, m = world.n_episodes, world.n_dogs
        draws = max(1, self.samples)
        branches = 3 * m * draws
        active = np.asarray(obs.active, dtype=bool)
        scores = np.full((draws, k, m, 3, 2), np.nan)
        if not active.any():
            return scores
        # Slots that may still run in the scratch world: the first time all of them,
        # later the episodes running at the last decision (the others stay stopped).
        previous = np.ones(k, dtype=bool) if self._in_scratch is None else self._in_scratch
        chosen = np.flatnonzero(previous | active).tolist()
        self._in_scratch = active.copy()
        snap = world.snapshot(chosen)
        for r in range(branches):
            slots = [r * k + e for e in chosen]
            try:
                scratch.restore(snap, into=slots)
            except ValueError:
                if r:
                    raise
                # The scratch world's own part (step counter, noise, obstacles present
                # and to drop) differs from the live one's: a whole restore of one
                # episode brings all of it over, then the slots are restored as usual.
                scratch.restore(world.snapshot(chosen[:1]), into=range(scratch.n_episodes))
                scratch.restore(snap, into=slots)
            if self.samples:  # a fresh stream per draw, the same for a draw's 3M branches
                draw = r // (3 * m)
                scratch.rng[slots] = _fresh_streams(world.rng[chosen], obs.step, draw)
        forced = np.full((branches * k, m), -1, dtype=np.int64)
        for r in range(branches):
            j, b = divmod(r % (3 * m), 3)
            forced[r * k : (r + 1) * k, j] = b
        for h in range(self.horizon):
            if scratch.done:
                break
            o = scratch.observe()
            if self.continuation is None:
                behaviour = strombom_behaviour(o)
            else:
                behaviour = np.asarray(self.continuation(o).behaviour, dtype=np.int64)
            if h < self.every:
                behaviour = np.where(forced >= 0, forced, behaviour)
            scratch.step(Decision(behaviour=behaviour, collect_index=o.furthest))
            self.scratch_steps += 1
        f_n = float(obs.f_n)
        sheep = scratch.sheep
        for d in range(draws):
            for e in np.flatnonzero(active):
                for j in range(m):
                    for b in range(3):
                        s = (3 * m * d + 3 * j + b) * k + e
                        scores[d, e, j, b] = self._score(scratch, s, sheep[s], f_n)
        return scores

    @staticmethod
    def _score(scratch: Any, slot: int, sheep: np.ndarray, f_n: float) -> tuple[float, float]:
        if scratch.success[slot]:
            return 0.0, float(scratch.steps[slot])
        gcm = sheep.mean(axis=0)
        if scratch.obstacles:
            route = scratch.route_goal(*gcm)
        else:
            route = float(np.linalg.norm(gcm - np.asarray(scratch.scenario.goal)))
        straggler = max(0.0, float(np.linalg.norm(sheep - gcm, axis=1).max()) - f_n)
        return 1.0, route + straggler
