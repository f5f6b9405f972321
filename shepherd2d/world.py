"""A batch of K independent shepherding episodes: the pipeline of one step.

``World.step`` runs the stages in the order data flows through them:

1. perceive (:mod:`.perception`): each dog's noisy view of the flock, its GCM and
   furthest sheep (computed by ``observe``, which the policy reads first);
2. behaviours (:mod:`.dogs`): each dog's target and step under the policy's decision;
3. forces (:mod:`.sheep`): each sheep's Strombom step;
4. physics (:mod:`.physics`): the desired displacements become velocities in one
   pymunk space per episode; sub-steps, contacts, hard walls and obstacles;
5. account (:mod:`.metrics`): behaviour counts, path, success.

Episodes never share state (each has its own space and random stream), so a batch
gives exactly the per-episode results of running each seed alone.  A :class:`StageTimes`
handed to ``observe`` and ``step`` collects the seconds of their stages (the benchmark's
view of the pipeline) without changing what they do.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import physics
from . import snapshot as snapshots
from .displacements import displace
from .episode_state import Packing, allocate, dimensions
from .geometry import ObstacleGeometry, empty_geometry, intruding_bodies
from .kernel_params import P_LAMBDA, P_PERC_SD, param_vector
from .metrics import EpisodeMetrics, account, episode_metrics, start_bounds
from .observation import Decision, Observation
from .obstacles import CircleObstacle, Obstacle, PolygonObstacle
from .perception import perceive
from .physics import (
    C_FUNCTIONS,
    IO_COLUMNS,
    EpisodeSpace,
    SpaceIO,
    advance_spaces,
    enforce_bounds,
    plan_substeps,
)
from .placement import (
    OVERLAP_TOL,
    FreeRegion,
    clearing_moves,
    free_place_moves,
    near_any,
    obstacle_bounds,
)
from .planner import planner_geometry
from .route import RouteField, build_route, empty_route, flock_waypoints, route_distance
from .scenario import (
    Scenario,
    ScenarioError,
    batch_problem,
    check_fields,
    check_obstacle,
    goal_room,
)
from .scenario.validation import MAX_OBSTACLES
from .snapshot import WorldSnapshot
from .terrain import Terrain

__all__ = ["StageTimes", "World"]

SPAWN_TRIES = 10_000
"""Draws per sheep to find a spawn point off the obstacles before giving up."""


def checked_seeds(seeds: Sequence[int]) -> list[int]:
    """The episode seeds as ints, or a ValueError naming the first that is not a whole
    number >= 0."""
    for i, seed in enumerate(seeds):
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seeds[{i}]: must be a whole number >= 0, got {seed!r}")
    return [int(s) for s in seeds]


@dataclass
class StageTimes:
    """Seconds spent in the stages of :meth:`World.observe` and :meth:`World.step`, summed
    over every call it was handed to (``world.step(decision, stage_times=times)``).

    Only the clock is read for it: the world runs exactly the steps it runs without one.
    What a caller's own clock around ``observe``, its policy and ``step`` measures beyond
    these is the rest of the step (obstacles due, the decision's checks, accounting) and
    the observation's read-only copies.
    """

    perceive: float = 0.0
    """The dogs' noisy view, GCM and furthest sheep (one compiled call for the batch),
    counted by the ``observe`` call that draws it (``step`` reuses that one)."""
    displacements: float = 0.0
    """The dogs' behaviours and the sheep rule: every body's desired displacement (one
    compiled call for the batch)."""
    physics: float = 0.0
    """The whole physics stage: the sub-step plan, the engine, the hard walls."""
    engine: float = 0.0
    """The part of ``physics`` spent in pymunk: each running episode's velocity write,
    sub-steps and bulk position read."""


class World:
    """K episodes of one scenario, advanced together; episode k uses ``seeds[k]``.

    Episodes that have ended (success or step budget) are frozen while the rest go
    on.  Obstacles are shared by every episode of the world.
    """

    def __init__(self, scenario: Scenario, seeds: Sequence[int]) -> None:
        if len(seeds) == 0:
            raise ValueError("seeds: need at least one episode")
        check_fields(scenario, source="World")  # a Scenario(...) no reader has judged
        problem = batch_problem(len(seeds), scenario.n_sheep, scenario.n_dogs)
        if problem is not None:  # refused before any memory is taken
            raise ValueError(f"seeds: {problem}")
        self.scenario = scenario
        self.seeds = checked_seeds(seeds)
        self.n_episodes = k = len(self.seeds)
        self.n_sheep = n = scenario.n_sheep
        self.n_dogs = m = scenario.n_dogs
        self.params = param_vector(scenario)
        self.t = 0
        self.obstacles: list[Obstacle] = []
        self._pending = sorted(
            (o for o in scenario.obstacles if o.appear_at > 0), key=lambda o: o.appear_at
        )
        # Per-episode state: every array with one row per episode is declared once, in
        # episode_state.EPISODE_STATE (row shape, dtype, start value, what a snapshot does
        # with it); the one sized by the spaces' body records comes once they exist.
        dims = dimensions(n, m, records=0, io_columns=IO_COLUMNS)
        allocate(self, k, {d: v for d, v in dims.items() if d != "records"})
        self._observed_at = -1
        self._observation: Observation | None = None
        self._goal = np.asarray(scenario.goal, dtype=float)
        self._goal.flags.writeable = False
        # Physics.
        self._episodes = [self._build_episode(e, seed) for e, seed in enumerate(self.seeds)]
        dims["records"] = self._episodes[0].record_count()
        allocate(self, k, dims, using="records")
        self._io: list[SpaceIO] = [
            ep.attach_io(self._disp[e]) for e, ep in enumerate(self._episodes)
        ]
        self._track_io(range(k))
        self._restores = 0
        self._packing: Packing | None = None
        """The captured arrays' packing for snapshots (made on the first, remade when an
        array is rebound)."""
        self._geometry: ObstacleGeometry = empty_geometry()
        self._route: RouteField = empty_route()
        self._bounds = np.zeros((0, 4))
        for obstacle in scenario.obstacles:
            if obstacle.appear_at == 0:
                self._insert_obstacle(obstacle)
        self._set_geometry()
        self._read_positions(range(k))
        self._bound(self.active)

    def _build_episode(
        self, episode: int, seed: int, initial: Sequence[Obstacle] | None = None
    ) -> EpisodeSpace:
        """Spawn positions and headings from the episode's seed, and its space; sheep
        spawn off ``initial`` (default: the scenario's obstacles present from the start)."""
        sc, model = self.scenario, self.scenario.model
        spawn_seq, stream_seq = np.random.SeedSequence(seed).spawn(2)
        gen = np.random.default_rng(spawn_seq)
        self.rng[episode] = stream_seq.generate_state(1, np.uint64)[0]
        lo, hi = np.asarray(sc.spawn[0]), np.asarray(sc.spawn[1])
        if initial is None:
            initial = [o for o in sc.obstacles if o.appear_at == 0]
        bounds = obstacle_bounds(initial)
        sheep = np.zeros((self.n_sheep, 2))
        for i in range(self.n_sheep):
            for _ in range(SPAWN_TRIES):
                p = gen.uniform(lo, hi)
                if not near_any(initial, bounds, p, model.sheep_radius):
                    break
            sheep[i] = p
        angles = gen.uniform(0.0, 2.0 * math.pi, self.n_sheep)
        self.heading[episode] = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        r, size = model.dog_radius, sc.paddock_size
        bodies = [(p, model.sheep_radius, model.sheep_mass) for p in sheep]
        bodies += [
            (np.clip(np.asarray(start, dtype=float), r, size - r), r, model.dog_mass)
            for start in sc.dog_start
        ]
        return EpisodeSpace(size=size, solver_iterations=model.solver_iterations, bodies=bodies)

    def restart_episodes(self, episodes: Sequence[int], seeds: Sequence[int]) -> None:
        """Begin a new episode in each of ``episodes`` with its seed (a vector env's
        autoreset); the other episodes are untouched.

        A restarted episode is bit-for-bit the episode a new world with that seed would
        run: fresh space, spawn, random stream and counters, and its first perception drawn
        now, as a new world's first ``observe`` would.  It starts among the world's current
        obstacles.  Refused (ValueError, nothing changed) for bad indices or seeds, and for
        a scenario with obstacles that appear later: their times count the world's steps.
        """
        if any(o.appear_at > 0 for o in self.scenario.obstacles):
            raise ValueError("restart_episodes: the scenario has obstacles with appear_at > 0")
        for e in episodes:
            if isinstance(e, bool) or not isinstance(e, int | np.integer):
                raise ValueError(f"episodes: expected whole numbers, got {e!r}")
        chosen = [int(e) for e in episodes]
        if len(chosen) != len(seeds):
            raise ValueError(f"seeds: {len(seeds)} seeds for {len(chosen)} episodes")
        if len(set(chosen)) != len(chosen):
            raise ValueError("episodes: an episode is listed twice")
        for e in chosen:
            if not 0 <= e < self.n_episodes:
                raise ValueError(f"episodes: expected 0..{self.n_episodes - 1}, got {e}")
        seeds = checked_seeds(seeds)
        if not chosen:
            return
        self.observe()  # the others' perception of this step is drawn before anything changes
        fresh = np.zeros(self.n_episodes, dtype=np.bool_)
        for e, seed in zip(chosen, seeds, strict=True):
            self.seeds[e] = seed
            episode = self._build_episode(e, seed, self.obstacles)
            for obstacle in self.obstacles:
                episode.add_obstacle(obstacle)
            self._episodes[e] = episode
            self._io[e] = episode.attach_io(self._disp[e])
            for array in (self.success, self.steps, self.counts, self.switches, self.path):
                array[e] = 0
            self.gcm_sum[e], self.stalled[e] = 0.0, 0
            self.behaviour[e], self.last_behaviour[e] = 0, -1
            self.target[e], self.waypoint[e] = 0.0, 0.0
            self.active[e] = True
            fresh[e] = True
        self._track_io(chosen)
        self._read_positions(chosen)
        # A spawn or dog start among obstacles dropped since may lie under one: those
        # bodies go to the nearest free place, as a drop's would.
        model = self.scenario.model
        need = intruding_bodies(
            self.pos[chosen],
            self.n_sheep,
            model.sheep_radius,
            model.dog_radius,
            self.scenario.paddock_size,
            self._geometry,
            OVERLAP_TOL,
        )
        regions: dict[float, FreeRegion] = {}
        for row in np.flatnonzero(need.any(axis=1)):
            e = chosen[row]
            moves = free_place_moves(
                e,
                self.pos[e],
                need[row],
                {},
                self.obstacles,
                self._geometry,
                regions,
                self.n_sheep,
                self.scenario,
                source="restart_episodes",
            )
            for b, q in moves:
                self._episodes[e].place(b, q, stop=True)
            self._read_positions([e])
        self._bound(fresh)
        self._perceive(self.rng, fresh)
        self._observation = self._frozen_observation()

    # ------------------------------------------------------------------ obstacles

    def add_obstacle(self, obstacle: Obstacle) -> None:
        """Drop an obstacle into every episode; bodies caught under it are moved out.

        The scenario file's rules apply (at least 4 m thick, inside the paddock, off the
        goal, leaving the goal region room for the flock, at most ``MAX_OBSTACLES`` in a
        world, counting those still to appear): a :class:`ScenarioError` naming the field
        otherwise.  An obstacle object is in a world at most once.  Every body the drop
        leaves overlapping an obstacle moves to a free place
        (:func:`.placement.clearing_moves`);
        when some body has none, the drop is refused and nothing changes.
        """
        if any(o is obstacle for o in self.obstacles):
            raise ValueError("add_obstacle: that obstacle is already in the world")
        if not isinstance(obstacle, CircleObstacle | PolygonObstacle):
            raise TypeError(f"add_obstacle: expected an obstacle, got {type(obstacle).__name__}")
        count = len(self.obstacles) + len(self._pending)
        if count >= MAX_OBSTACLES:
            raise ScenarioError(
                "add_obstacle",
                "obstacle",
                f"the world holds {count} obstacles (with those still to appear), "
                f"the most allowed is {MAX_OBSTACLES}",
            )
        self._drop(obstacle, later=self._pending)

    def _drop(self, obstacle: Obstacle, later: Sequence[Obstacle] = ()) -> None:
        """Check, then drop ``obstacle`` into every episode (``later``: the obstacles still
        to appear, which the goal region must also leave room for)."""
        check_obstacle(obstacle, self.scenario, source="add_obstacle", where="obstacle")
        free, need = goal_room(self.scenario, [*self.obstacles, *later, obstacle])
        if free < need:
            raise ScenarioError(
                "add_obstacle",
                "obstacle",
                f"leaves the goal region {free:.1f} m^2 free, the flock needs about {need:.1f} m^2",
            )
        geometry = planner_geometry([*self.obstacles, obstacle], self.scenario)
        moves = clearing_moves(  # may refuse: nothing changed yet
            self.pos, self.n_sheep, self.n_dogs, self.scenario, self.obstacles, obstacle, geometry
        )
        self._insert_obstacle(obstacle)
        for e, episode_moves in enumerate(moves):
            for b, q in episode_moves:
                self._episodes[e].place(b, q, stop=True)
            if episode_moves:
                self._read_positions([e])
        self._set_geometry(geometry)
        self._bound(self.steps == 0)

    def remove_obstacle(self, obstacle: Obstacle) -> None:
        """Take an obstacle out of every episode."""
        index = next((i for i, o in enumerate(self.obstacles) if o is obstacle), None)
        if index is None:
            raise ValueError("remove_obstacle: that obstacle is not in the world")
        for episode in self._episodes:
            episode.remove_obstacle(obstacle)
        del self.obstacles[index]
        self._bounds = np.delete(self._bounds, index, axis=0)
        self._set_geometry()
        self._bound(self.steps == 0)

    def _set_geometry(self, geometry: ObstacleGeometry | None = None) -> None:
        """The dog planner's geometry (``geometry``, when already built for the current
        obstacles) and the flock's route."""
        if geometry is None:
            geometry = planner_geometry(self.obstacles, self.scenario)
        self._geometry = geometry
        self._route = build_route(self._geometry, self.scenario)
        self._terrain = Terrain(self._geometry, self._route)

    @property
    def route(self) -> RouteField:
        """The flock's route to the goal for the current obstacles (``cells == 0``: none)."""
        return self._route

    def _insert_obstacle(self, obstacle: Obstacle) -> None:
        self.obstacles.append(obstacle)
        self._bounds = np.vstack([self._bounds, np.asarray(obstacle.bounds(), dtype=float)])
        for episode in self._episodes:
            episode.add_obstacle(obstacle)

    # ------------------------------------------------------------------ the step

    def observe(self, *, stage_times: StageTimes | None = None) -> Observation:
        """The dogs' perception of every episode at the current step (computed once per step;
        ``stage_times`` gets the perception's seconds added when this call draws it)."""
        if self._observed_at != self.t or self._observation is None:
            if stage_times is not None:
                start = time.perf_counter()
            self._perceive(self.rng)
            if stage_times is not None:
                stage_times.perceive += time.perf_counter() - start
            self._observed_at = self.t
            self._observation = self._frozen_observation()
        return self._observation

    def _frozen_observation(self) -> Observation:
        """Read-only copies of the perception: a policy cannot move the world through
        them, and an observation kept for later does not change when the world steps."""

        arrays = [
            a.copy()
            for a in (
                self._perceived,
                self._gcm,
                self._furthest,
                self._d_gcm_goal,
                self._d_far_gcm,
                self.pos[:, self.n_sheep :],
                self.active,
            )
        ]
        waypoint = None
        if self._route.cells:  # round obstacles: where the flock heads for from its GCM
            waypoint = np.empty_like(self._gcm)
            gx, gy = self.scenario.goal
            flock_waypoints(self._gcm, self.active, self._route, self._geometry, gx, gy, waypoint)
            arrays.append(waypoint)
        for a in arrays:
            a.flags.writeable = False
        perceived, gcm, furthest, d_gcm_goal, d_far_gcm, dogs, active = arrays[:7]
        return Observation(
            perceived=perceived,
            gcm=gcm,
            furthest=furthest,
            d_gcm_goal=d_gcm_goal,
            d_far_gcm=d_far_gcm,
            dogs=dogs,
            goal=self._goal,
            f_n=self.scenario.f_n,
            r_a=self.scenario.model.r_a,
            diagonal=self.scenario.diagonal,
            active=active,
            step=self._observed_at,
            waypoint=waypoint,
            size=self.scenario.paddock_size,
        )

    def _perceive(self, rng: np.ndarray, which: np.ndarray | None = None) -> None:
        """Perception into the world's buffers for the active episodes (or ``which``),
        drawing from ``rng`` (the benchmark times it on a copy of the streams)."""
        perceive(
            self.pos,
            self.n_sheep,
            self.n_dogs,
            self.params,
            rng,
            self.active if which is None else which,
            self._perceived,
            self._gcm,
            self._furthest,
            self._d_gcm_goal,
            self._d_far_gcm,
            self._terrain,
        )

    def step(
        self, decision: Decision | np.ndarray, *, stage_times: StageTimes | None = None
    ) -> None:
        """Advance every active episode by one step under the given behaviours.

        The stages run in pipeline order: obstacles due at this step drop in; perception
        (this step's ``observe``, drawn now if nobody asked for it yet); the decision's
        checks; the desired displacements (behaviours and forces); physics; accounting.
        ``stage_times``, if given, gets the seconds of perception (when drawn here), the
        displacements, physics and the engine added; it changes nothing else.
        """
        if stage_times is not None and not isinstance(stage_times, StageTimes):
            raise TypeError(f"stage_times: expected StageTimes, got {type(stage_times).__name__}")
        if not self.active.any():
            return
        while self._pending and self._pending[0].appear_at <= self.t:
            self._drop(self._pending[0], later=self._pending[1:])  # refused: still pending
            self._pending.pop(0)
        self.observe(stage_times=stage_times)
        behaviour, collect_index, drive_angle = self._checked_decision(decision)
        velocity = None
        if isinstance(decision, Decision) and decision.velocity is not None:
            velocity = decision.checked_velocity(
                n_episodes=self.n_episodes, n_dogs=self.n_dogs, active=self.active
            )
        self.behaviour[self.active] = behaviour[self.active]  # finished episodes keep theirs
        if stage_times is not None:
            start = time.perf_counter()
        self._desired_displacements(
            self.behaviour, collect_index, drive_angle, self.heading, self.rng
        )
        if velocity is not None:
            self._direct_control(velocity)
        if stage_times is not None:
            stage_times.displacements += time.perf_counter() - start
        prev = self.pos.copy()
        if stage_times is not None:
            start = time.perf_counter()
        running = self._physics_step(prev, stage_times)
        if stage_times is not None:
            stage_times.physics += time.perf_counter() - start
        self.t += 1
        self.steps[running] += 1
        account(
            self.pos,
            prev,
            self.n_sheep,
            self.n_dogs,
            self.params,
            self.scenario.goal_radius,
            self.active,
            self.behaviour,
            self.last_behaviour,
            self.counts,
            self.switches,
            self.path,
            self.gcm_sum,
            self.success,
            self.stalled,
        )
        self.active &= ~self.success & (self.steps < self.scenario.max_steps)

    def _checked_decision(
        self, decision: Decision | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not isinstance(decision, Decision):
            decision = Decision(behaviour=decision)
        behaviour, collect_index, drive_angle = decision.checked(
            n_episodes=self.n_episodes, n_dogs=self.n_dogs, n_sheep=self.n_sheep, active=self.active
        )
        return (
            behaviour,
            self._furthest if collect_index is None else collect_index,
            self._no_turn if drive_angle is None else drive_angle,
        )

    def _desired_displacements(
        self,
        behaviour: np.ndarray,
        collect_index: np.ndarray,
        drive_angle: np.ndarray,
        heading: np.ndarray,
        rng: np.ndarray,
    ) -> None:
        """Behaviours and forces: every body's desired displacement into ``_disp``."""
        displace(
            self.pos,
            heading,
            self.n_sheep,
            self.n_dogs,
            self.params,
            rng,
            self.active,
            behaviour,
            collect_index,
            drive_angle,
            self._perceived,
            self._gcm,
            self._terrain,
            self._disp,
            self.target,
            self.waypoint,
        )

    def _direct_control(self, velocity: np.ndarray) -> None:
        """Every running episode's dogs walk at ``velocity`` (K, M, 2; fractions of their
        top speed) this step, replacing what their behaviours asked: the physics alone then
        moves them (:attr:`Decision.velocity`)."""
        running = self.active
        step = velocity[running] * self.scenario.model.delta_s
        n = self.n_sheep
        self._disp[running, n : n + self.n_dogs] = step
        self.target[running] = self.pos[running, n:] + step
        self.waypoint[running] = self.target[running]

    def _physics_step(self, prev: np.ndarray, stage_times: StageTimes | None = None) -> list[int]:
        """Advance the running episodes' spaces by one step from the positions ``prev``;
        returns their indices."""
        plan_substeps(
            self.pos,
            self._disp,
            self.n_sheep,
            self.n_dogs,
            self.params,
            self.active,
            self.scenario.model.max_substep_travel,
            self._substeps,
            self._trial,
        )
        active = np.flatnonzero(self.active)
        running = active.tolist()
        if stage_times is not None:
            start = time.perf_counter()
        if self._compiled_io:
            advance_spaces(
                self._io_table,
                active,
                self._substeps,
                self._trial,
                C_FUNCTIONS,
                self.pos,
                self.n_sheep + self.n_dogs,
            )
        else:
            substeps, trial = self._substeps.tolist(), self._trial.tolist()
            for e in running:
                self._io[e].advance(substeps[e], trial[e])
            self._read_positions(running)
        if stage_times is not None:
            stage_times.engine += time.perf_counter() - start
        self._moved[:] = False
        if enforce_bounds(
            self.pos,
            prev,
            self.n_sheep,
            self.n_dogs,
            self.params,
            self.active,
            self._terrain,
            self._moved,
        ):
            for e, b in zip(*np.nonzero(self._moved), strict=True):
                self._episodes[e].place(b, self.pos[e, b])
            for e in np.unique(np.nonzero(self._moved)[0]):
                self._read_positions([e])
        return running

    def _track_io(self, episodes: Sequence[int] | range) -> None:
        """Note the addresses of the new spaces of ``episodes`` for :func:`advance_spaces`;
        the compiled step is used while every space is on the fast path (and
        :data:`.physics.COMPILED` is on)."""
        for e in episodes:
            if self._io[e].fast:
                self._io_table[e] = self._io[e].addresses()
        self._compiled_io = physics.COMPILED and all(io.fast for io in self._io)

    def _read_positions(self, episodes: Sequence[int] | range) -> None:
        for e in episodes:
            self._io[e].read_into(self.pos[e])

    def _bound(self, which: np.ndarray) -> None:
        """``bound_steps`` of the episodes ``which`` (K bools) from their present positions
        and obstacles: called only for starts (a new world, a restart, and a start changed
        by hand before its first step: ``set_state``, ``add_obstacle``,
        ``remove_obstacle``), never while an episode runs."""
        if which.any():
            start_bounds(
                self.pos,
                self.n_sheep,
                self.n_dogs,
                self.params,
                self.scenario.goal_radius,
                self._terrain,
                which,
                self.bound_steps,
            )

    def set_noise(self, *, actuation: float | None = None, perception: float | None = None) -> None:
        """Run the episodes on with new noise levels (each in [0, 1]; None keeps a level).

        The world's scenario becomes ``scenario.replace(actuation_noise=..., perception_noise=...)``
        and the kernels' noise slots are recomputed from it; positions, headings, random
        streams, obstacles and counters stay as they are.  The actuation noise applies from
        the next ``step``, the perception noise from the next perception drawn (one already
        drawn for this step is kept, so no random number is drawn twice).  A bad level is a
        :class:`ScenarioError` naming the field, and then nothing is changed.
        """
        changes: dict[str, float] = {}
        if actuation is not None:
            changes["actuation_noise"] = actuation
        if perception is not None:
            changes["perception_noise"] = perception
        if not changes:
            return
        scenario = self.scenario.replace(**changes)
        fresh = param_vector(scenario)
        self.params[P_LAMBDA] = fresh[P_LAMBDA]
        self.params[P_PERC_SD] = fresh[P_PERC_SD]
        self.scenario = scenario

    def set_state(
        self,
        episode: int,
        *,
        sheep: np.ndarray | None = None,
        dogs: np.ndarray | None = None,
        heading: np.ndarray | None = None,
    ) -> None:
        """Place the bodies of one episode by hand (between steps), e.g. to build a test case.

        Velocities are zeroed; the next step starts from these positions.  Positions
        outside the paddock (within a body radius of a wall) or inside an obstacle (any
        part of the body's disc) are refused with a ValueError, and then nothing is
        changed.
        """
        if not (isinstance(episode, int | np.integer) and 0 <= episode < self.n_episodes):
            raise ValueError(f"episode: expected 0..{self.n_episodes - 1}, got {episode!r}")
        model = self.scenario.model
        placements = []
        for values, offset, count, name, radius in (
            (sheep, 0, self.n_sheep, "sheep", model.sheep_radius),
            (dogs, self.n_sheep, self.n_dogs, "dogs", model.dog_radius),
        ):
            if values is not None:
                arr = self._checked_positions(name, values, count, radius)
                placements.extend((offset + i, p) for i, p in enumerate(arr))
        if heading is not None:
            h = np.asarray(heading, dtype=float)
            if h.shape != (self.n_sheep, 2) or not np.all(np.isfinite(h)):
                raise ValueError(f"heading: expected {self.n_sheep} finite (x, y) directions")
            self.heading[episode] = h
        for body, p in placements:
            self._episodes[episode].place(body, p, stop=True)
        self._read_positions([episode])
        if self.steps[episode] == 0:  # a start set by hand: the bound is of this start
            self._bound(np.arange(self.n_episodes) == episode)
        self._observed_at = -1
        self._observation = None

    def _checked_positions(
        self, name: str, values: np.ndarray, count: int, radius: float
    ) -> np.ndarray:
        arr = np.asarray(values, dtype=float)
        if arr.shape != (count, 2) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: expected {count} finite (x, y) positions")
        lo, hi = radius, self.scenario.paddock_size - radius
        for i, p in enumerate(arr):
            if not (lo <= p[0] <= hi and lo <= p[1] <= hi):
                raise ValueError(
                    f"{name}[{i}]: {p.tolist()} lies outside the paddock [{lo}, {hi}]^2 "
                    f"(a body of radius {radius})"
                )
            if near_any(self.obstacles, self._bounds, p, radius):
                raise ValueError(
                    f"{name}[{i}]: {p.tolist()} lies inside an obstacle "
                    f"(the disc of a body of radius {radius} reaches into it)"
                )
        return arr

    # ------------------------------------------------------------------ snapshots

    def snapshot(self, episodes: Sequence[int] | None = None) -> WorldSnapshot:
        """Everything that decides the future of ``episodes`` (default: all), between steps.

        The episodes' arrays, seeds and pymunk state (velocities, bias velocities, cached
        contacts, broad phase), and the world's step counter, noise levels and obstacles
        (present and still to drop); see :mod:`.snapshot`.  Plain data: it pickles.
        Taking one changes nothing.  :class:`~.snapshot.SnapshotUnsupportedError` where
        exact snapshots cannot run here (``snapshot_support()`` says why).
        """
        chosen = snapshots.chosen_slots(
            "episodes", episodes, self.n_episodes, range(self.n_episodes)
        )
        snapshots.supported("snapshot")
        packing = self._state_packing()
        return WorldSnapshot(
            episodes=tuple(chosen),
            seeds=tuple(self.seeds[e] for e in chosen),
            n_sheep=self.n_sheep,
            n_dogs=self.n_dogs,
            scenario=self.scenario,
            params=self.params.copy(),
            t=self.t,
            observed=self._observation_drawn(),
            obstacles=tuple(self.obstacles),
            pending=tuple(self._pending),
            packed=packing.gather(chosen),
            layout=packing.layout,
            engines=snapshots.capture_engines([self._episodes[e] for e in chosen], self.obstacles),
            _terrain=(self._geometry, self._route, self._terrain),
        )

    def restore(self, snapshot: WorldSnapshot, into: Sequence[int] | None = None) -> None:
        """Put a snapshot's episodes back, into their own slots or into the slots ``into``
        (a snapshot of one episode into any number of them: one state branched K ways).

        Each restored episode continues bit for bit as the episode it was taken of,
        given the same decisions.  Into every slot, the world's step counter, noise
        levels and obstacles become the snapshot's too; into some slots, they must be
        the snapshot's already (obstacles belong to the whole batch).  A bad snapshot,
        slot or mismatch is a ValueError naming it, and then nothing has changed.
        """
        snap = snapshot
        if not isinstance(snap, WorldSnapshot):
            raise TypeError(f"restore: expected a WorldSnapshot, got {type(snap).__name__}")
        snapshots.supported("restore")
        snapshots.check_fields(snap)
        slots = snapshots.chosen_slots("into", into, self.n_episodes, snap.episodes)
        if len(snap) != 1 and len(slots) != len(snap):
            raise ValueError(
                f"into: {len(slots)} slots for a snapshot of {len(snap)} episodes "
                "(a snapshot of one episode goes into any number)"
            )
        whole = len(slots) == self.n_episodes
        packing = self._state_packing()
        target = snapshots.Target(
            n_sheep=self.n_sheep,
            n_dogs=self.n_dogs,
            layout=packing.layout,
            scenario=self.scenario,
            params=self.params,
            obstacles=self.obstacles,
            pending=self._pending,
            t=self.t,
            observed=self._observation_drawn(),
        )
        snapshots.check_fits(snap, target, whole)
        # Everything the snapshot holds is checked before anything is written: its arrays
        # against its own obstacles, its engine states against the spaces they go into.
        same = snapshots.same_obstacles(snap.obstacles, self.obstacles)
        if same:
            geometry, obstacles = self._geometry, self.obstacles
        elif snap._terrain is not None:
            geometry, obstacles = snap._terrain[0], list(snap.obstacles)
        else:
            geometry, obstacles = planner_geometry(snap.obstacles, snap.scenario), snap.obstacles
        snapshots.check_contents(snap, geometry)
        spaces = [self._episodes[slots[k if len(snap) > 1 else 0]] for k in range(len(snap))]
        snapshots.check_engines(snap, spaces, obstacles)
        pick = [0] * len(slots) if len(snap) == 1 else list(range(len(slots)))
        if same:  # (else the spaces get the snapshot's obstacles first: checked above)
            for k, e in enumerate(slots):
                engine = snap.engines[pick[k]]
                why = snapshots.engine_mismatch(self._episodes[e], obstacles, engine)
                if why:
                    raise ValueError(f"restore: slot {e}: {why}")
        self._restores += 1
        if whole:
            self._take_obstacles_of(snap)
            self.t = snap.t
            self.scenario = snap.scenario
            self.params[:] = snap.params
        elif not self._observation_drawn():
            self.observe()  # the other episodes' perception of this step, before any change
        for k, e in enumerate(slots):
            snapshots.restore_engine(self._episodes[e], self.obstacles, snap.engines[pick[k]])
            self.seeds[e] = snap.seeds[pick[k]]
        packing.scatter(slots, snap.packed, pick)
        # Re-read the positions: the bulk I/O keeps the last read as the start of the next
        # step (the contact trial puts the bodies back there).
        self._read_positions(slots)
        if whole and not snap.observed:
            self._observed_at, self._observation = -1, None
            return
        if not snap.observed:  # their perception of this step, from their own streams
            fresh = np.zeros(self.n_episodes, dtype=np.bool_)
            fresh[slots] = self.active[slots]
            self._perceive(self.rng, fresh)
        self._observed_at = self.t
        self._observation = self._frozen_observation()

    def blank(self, n_episodes: int) -> World:
        """A new world of this scenario with ``n_episodes`` slots, all on the first
        episode's seed: a scratch world for restores (every slot is overwritten by one
        before it is run), as the lookahead oracle uses (:class:`~.observation.TrueWorld`)."""
        return World(self.scenario, [self.seeds[0]] * n_episodes)

    @property
    def restores(self) -> int:
        """How many times this world was restored from a snapshot."""
        return self._restores

    def _observation_drawn(self) -> bool:
        """Whether this step's perception has been drawn."""
        return self._observed_at == self.t and self._observation is not None

    def _state_packing(self) -> Packing:
        """The packing of the captured per-episode arrays, made once and kept while the
        world holds the same array objects."""
        arrays = tuple(getattr(self, name) for name in snapshots.EPISODE_ARRAYS)
        if self._packing is None or not self._packing.holds(arrays):
            self._packing = Packing.of(snapshots.EPISODE_ARRAYS, arrays, self.n_episodes)
        return self._packing

    def _take_obstacles_of(self, snap: WorldSnapshot) -> None:
        """The snapshot's obstacles (present and pending) in the world and its spaces."""
        self._pending = list(snap.pending)
        if snapshots.same_obstacles(snap.obstacles, self.obstacles):
            return
        for obstacle in self.obstacles:
            for episode in self._episodes:
                episode.remove_obstacle(obstacle)
        self.obstacles = list(snap.obstacles)
        self._bounds = obstacle_bounds(self.obstacles)
        for obstacle in self.obstacles:
            for episode in self._episodes:
                episode.add_obstacle(obstacle)
        if snap._terrain is not None:
            self._geometry, self._route, self._terrain = snap._terrain
        else:
            self._set_geometry()

    # ------------------------------------------------------------------ read-out

    @property
    def last_observation(self) -> Observation | None:
        """The most recent perception (of this step or the one before), computed by nobody
        but ``observe``; None before the first. Reading it draws no random numbers."""
        return self._observation

    @property
    def spaces(self) -> list:
        """The pymunk space of each episode, for drawing and inspection, and for the
        engine's own settings, such as the benchmark's choice of spatial index.  Adding,
        removing or moving bodies or shapes here would put the world out of step with
        its arrays: use ``set_state`` and ``add_obstacle``."""
        return [episode.space for episode in self._episodes]

    @property
    def desired_displacement(self) -> np.ndarray:
        """(K, N+M, 2) displacement the rules asked of each body on the last step,
        before the engine resolved contacts."""
        return self._disp[:, : self.n_sheep + self.n_dogs]

    @property
    def done(self) -> bool:
        return not bool(self.active.any())

    @property
    def sheep(self) -> np.ndarray:
        """(K, N, 2) sheep positions."""
        return self.pos[:, : self.n_sheep]

    @property
    def dogs(self) -> np.ndarray:
        """(K, M, 2) dog positions."""
        return self.pos[:, self.n_sheep :]

    def route_goal(self, x: float, y: float) -> float:
        """Route length from (x, y) to the goal round the current obstacles (the straight
        distance where the segment is clear, always without obstacles)."""
        g, r = self._geometry, self._route
        gx, gy = self.scenario.goal
        return float(
            route_distance(
                float(x),
                float(y),
                gx,
                gy,
                g,
                r.cells,
                r.cell,
                r.clearance,
                r.dist,
            )
        )

    def metrics(self) -> list[EpisodeMetrics]:
        """One :class:`EpisodeMetrics` per episode, as things stand."""
        gcm = self.sheep.mean(axis=1)
        return episode_metrics(
            seeds=self.seeds,
            sheep=self.sheep,
            goal=np.asarray(self.scenario.goal),
            success=self.success,
            steps=self.steps,
            gcm_sum=self.gcm_sum,
            counts=self.counts,
            switches=self.switches,
            path=self.path,
            stalled=self.stalled,
            route_goal=None if self._route.cells == 0 else [self.route_goal(*p) for p in gcm],
            bound_steps=self.bound_steps,
        )
