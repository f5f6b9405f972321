"""A batch of K independent shepherding episodes on pymunk.

Each episode has its own ``pymunk.Space`` (a fresh one per world) with static
segment walls, static obstacle shapes and one dynamic circle body per sheep and
dog.  Each step the compiled kernels turn the Strombom rules and the dogs'
behaviours into a desired displacement per body; it is applied as a velocity
change (an impulse m * dv) and the engine integrates it, resolving contacts with
walls, obstacles and other bodies.  Positions come back in bulk with
``pymunk.batch``.  Episodes never share state, so a batch gives exactly the
per-episode results of running each seed alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pymunk
import pymunk.batch as pmb

from . import kernels
from .metrics import EpisodeMetrics
from .observation import COLLECT, DRIVE, REST, Decision, Observation
from .obstacles import CircleObstacle, Obstacle, PolygonObstacle
from .physics import SpaceIO
from .scenario import Scenario

__all__ = ["World"]

WALL_THICKNESS = 10.0
"""Half-thickness of the static wall segments (m); far more than any sub-step's travel."""
CLEARANCE_MARGIN = 1.0
"""Extra distance the dog's targets and way-points keep from obstacles (m)."""
CIRCLE_NODES = 12
"""Way-points placed around each circular obstacle for the dog's planner."""


def _param_vector(scenario: Scenario) -> np.ndarray:
    m = scenario.model
    n = scenario.n_sheep
    prm = np.zeros(kernels.N_PARAMS)
    prm[kernels.P_R_S], prm[kernels.P_R_A] = m.r_s, m.r_a
    prm[kernels.P_RHO_A], prm[kernels.P_C], prm[kernels.P_RHO_S] = m.rho_a, m.c, m.rho_s
    prm[kernels.P_H], prm[kernels.P_E] = m.h, m.e
    prm[kernels.P_DELTA], prm[kernels.P_DELTA_S], prm[kernels.P_P_GRAZE] = (
        m.delta,
        m.delta_s,
        m.p_graze,
    )
    prm[kernels.P_STOP_R] = m.stop_factor * m.r_a
    prm[kernels.P_COLLECT_OFF] = m.collect_offset_factor * m.r_a
    prm[kernels.P_DRIVE_OFF] = m.drive_offset_factor * m.r_a * math.sqrt(n)
    act = scenario.actuation_noise
    # 'literal' adds lambda metres to a unit vector (Eq. 15 as printed); the other
    # readings measure lambda in units of its own range 3 * R1 (docs/MODEL.md).
    prm[kernels.P_LAMBDA] = (
        m.noise_lambda(act, n) if m.noise_model == "literal" else m.noise_gain * act
    )
    prm[kernels.P_GOAL_X], prm[kernels.P_GOAL_Y] = scenario.goal
    prm[kernels.P_SIZE] = scenario.paddock_size
    prm[kernels.P_DOG_R] = m.dog_radius
    prm[kernels.P_SHEEP_R] = m.sheep_radius
    prm[kernels.P_PERC_SD] = scenario.perception_noise * m.perception_scale * scenario.f_n
    prm[kernels.P_GRAZE_REP] = 1.0 if m.graze_repulsion else 0.0
    prm[kernels.P_N_NEIGH] = m.n_neighbours
    prm[kernels.P_NOISE_MODEL] = kernels.NOISE_CODES[m.noise_model]
    prm[kernels.P_CLEAR_MARGIN] = CLEARANCE_MARGIN
    return prm


class World:
    """K episodes of one scenario, advanced together; episode k uses ``seeds[k]``.

    Episodes that have ended (success or step budget) are frozen while the rest go
    on.  Obstacles are shared by every episode of the world.
    """

    def __init__(self, scenario: Scenario, seeds: Sequence[int]) -> None:
        if len(seeds) == 0:
            raise ValueError("seeds: need at least one episode")
        self.scenario = scenario
        self.seeds = [int(s) for s in seeds]
        self.n_episodes = k = len(self.seeds)
        self.n_sheep = n = scenario.n_sheep
        self.n_dogs = m = scenario.n_dogs
        self.params = _param_vector(scenario)
        self.t = 0
        self.obstacles: list[Obstacle] = []
        self._pending = sorted(
            (o for o in scenario.obstacles if o.appear_at > 0), key=lambda o: o.appear_at
        )
        self.pos = np.zeros((k, n + m, 2))
        self.heading = np.zeros((k, n, 2))
        self.rng = np.zeros(k, dtype=np.uint64)
        self.success = np.zeros(k, dtype=np.bool_)
        self.steps = np.zeros(k, dtype=np.int64)
        self.active = np.ones(k, dtype=np.bool_)
        self.counts = np.zeros((k, 3), dtype=np.int64)
        self.switches = np.zeros(k, dtype=np.int64)
        self.path = np.zeros(k)
        self.gcm_sum = np.zeros(k)
        self.last_behaviour = np.full((k, m), -1, dtype=np.int64)
        self.behaviour = np.zeros((k, m), dtype=np.int64)
        self.target = np.zeros((k, m, 2))
        self.waypoint = np.zeros((k, m, 2))
        self._perceived = np.zeros((k, m, n, 2))
        self._gcm = np.zeros((k, m, 2))
        self._far = np.zeros((k, m), dtype=np.int64)
        self._d_goal = np.zeros((k, m))
        self._d_far = np.zeros((k, m))
        self._observed_at = -1
        self._substeps = np.zeros(k, dtype=np.int64)
        self._moved = np.zeros((k, n + m), dtype=np.bool_)
        self._trial = np.zeros(k, dtype=np.bool_)
        self.spaces: list[pymunk.Space] = []
        self._bodies: list[list[pymunk.Body]] = []
        self._obstacle_shapes: list[dict[int, list[pymunk.Shape]]] = []
        for episode, seed in enumerate(self.seeds):
            self._build_episode(episode, seed)
        self._n_records = self._count_records()
        self._disp = np.zeros((k, self._n_records, 2))
        # One step lasts one time unit, so a displacement per step is a velocity.
        self._io = [SpaceIO(space, self._disp[e]) for e, space in enumerate(self.spaces)]
        self._geometry = _empty_geometry()
        for obstacle in scenario.obstacles:
            if obstacle.appear_at == 0:
                self._insert_obstacle(obstacle, displace=False)
        self._rebuild_geometry()
        self._read_positions(range(k))

    # ------------------------------------------------------------------ set-up

    def _build_episode(self, episode: int, seed: int) -> None:
        sc, model = self.scenario, self.scenario.model
        spawn_seq, stream_seq = np.random.SeedSequence(seed).spawn(2)
        gen = np.random.default_rng(spawn_seq)
        self.rng[episode] = stream_seq.generate_state(1, np.uint64)[0]
        lo, hi = np.asarray(sc.spawn[0]), np.asarray(sc.spawn[1])
        initial = [o for o in sc.obstacles if o.appear_at == 0]
        sheep = np.zeros((self.n_sheep, 2))
        for i in range(self.n_sheep):
            for _ in range(10_000):
                p = gen.uniform(lo, hi)
                if not any(o.contains(p, model.sheep_radius) for o in initial):
                    break
            sheep[i] = p
        angles = gen.uniform(0.0, 2.0 * math.pi, self.n_sheep)
        self.heading[episode] = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        size = sc.paddock_size
        space = pymunk.Space()
        space.iterations = model.solver_iterations
        w = WALL_THICKNESS
        lo, hi = -2 * w, size + 2 * w  # segments overlap at the corners: no gap to slip out
        walls = (
            ((lo, -w), (hi, -w)),
            ((size + w, lo), (size + w, hi)),
            ((hi, size + w), (lo, size + w)),
            ((-w, hi), (-w, lo)),
        )
        for a, b in walls:
            wall = pymunk.Segment(space.static_body, a, b, w)
            wall.friction = 0.0
            wall.elasticity = 0.0
            space.add(wall)
        bodies = []
        for i in range(self.n_sheep):
            bodies.append(self._add_body(space, sheep[i], model.sheep_radius, model.sheep_mass))
        for start in sc.dog_start:
            r = model.dog_radius
            clamped = np.clip(np.asarray(start, dtype=float), r, size - r)
            bodies.append(self._add_body(space, clamped, r, model.dog_mass))
        self.spaces.append(space)
        self._bodies.append(bodies)
        self._obstacle_shapes.append({})

    @staticmethod
    def _add_body(
        space: pymunk.Space, position: np.ndarray, radius: float, mass: float
    ) -> pymunk.Body:
        body = pymunk.Body(mass, math.inf)
        body.position = (float(position[0]), float(position[1]))
        shape = pymunk.Circle(body, radius)
        shape.friction = 0.0
        shape.elasticity = 0.0
        space.add(body, shape)
        return body

    def _count_records(self) -> int:
        buf = pmb.Buffer()
        pmb.get_space_bodies(self.spaces[0], pmb.BodyFields.POSITION, buf)
        return len(np.frombuffer(buf.float_buf())) // 2

    # ------------------------------------------------------------------ obstacles

    def add_obstacle(self, obstacle: Obstacle) -> None:
        """Drop an obstacle into every episode; bodies caught under it are pushed out."""
        self._insert_obstacle(obstacle, displace=True)
        self._rebuild_geometry()

    def remove_obstacle(self, obstacle: Obstacle) -> None:
        """Take an obstacle out of every episode."""
        index = next((i for i, o in enumerate(self.obstacles) if o is obstacle), None)
        if index is None:
            raise ValueError("remove_obstacle: that obstacle is not in the world")
        key = id(obstacle)
        for space, shapes in zip(self.spaces, self._obstacle_shapes, strict=True):
            space.remove(*shapes.pop(key))
        del self.obstacles[index]
        self._rebuild_geometry()

    def _insert_obstacle(self, obstacle: Obstacle, *, displace: bool) -> None:
        self.obstacles.append(obstacle)
        for episode, space in enumerate(self.spaces):
            shapes: list[pymunk.Shape] = []
            if isinstance(obstacle, CircleObstacle):
                shapes.append(pymunk.Circle(space.static_body, obstacle.radius, obstacle.center))
            else:
                for piece in obstacle.convex_pieces():
                    shapes.append(pymunk.Poly(space.static_body, piece))
            for shape in shapes:
                shape.friction = 0.0
                shape.elasticity = 0.0
            space.add(*shapes)
            self._obstacle_shapes[episode][id(obstacle)] = shapes
            if displace:
                self._push_bodies_out(episode, obstacle)

    def _push_bodies_out(self, episode: int, obstacle: Obstacle) -> None:
        """Move bodies whose centre lies under a new obstacle to its nearest free edge.

        The engine then separates whatever still overlaps; a body left with its centre
        inside a solid could otherwise be expelled on the wrong side.
        """
        model = self.scenario.model
        moved = False
        for b, body in enumerate(self._bodies[episode]):
            radius = model.sheep_radius if b < self.n_sheep else model.dog_radius
            p = np.array(body.position)
            if not obstacle.contains(p, radius):
                continue
            q = _nearest_exterior(obstacle, p, radius + 0.05)
            size = self.scenario.paddock_size
            q = np.clip(q, radius, size - radius)
            body.position = (float(q[0]), float(q[1]))
            moved = True
        if moved:
            self._read_positions([episode])

    def _rebuild_geometry(self) -> None:
        self._geometry = _planner_geometry(self.obstacles, self.scenario)

    # ------------------------------------------------------------------ stepping

    def _read_positions(self, episodes: Sequence[int] | range) -> None:
        for episode in episodes:
            self._io[episode].read_into(self.pos[episode])

    def _perceive(self, rng: np.ndarray) -> None:
        kernels.observe(
            self.pos,
            self.n_sheep,
            self.n_dogs,
            self.params,
            rng,
            self.active,
            self._perceived,
            self._gcm,
            self._far,
            self._d_goal,
            self._d_far,
        )

    def _act(
        self, behaviour: np.ndarray, collect_index: np.ndarray, heading: np.ndarray, rng: np.ndarray
    ) -> None:
        g = self._geometry
        kernels.act(
            self.pos,
            heading,
            self.n_sheep,
            self.n_dogs,
            self.params,
            rng,
            self.active,
            behaviour,
            collect_index,
            self._perceived,
            self._gcm,
            g["verts"],
            g["piece_start"],
            g["circles"],
            g["outline_verts"],
            g["outline_start"],
            g["nodes"],
            g["vis"],
            self._disp,
            self.target,
            self.waypoint,
        )

    def observe(self) -> Observation:
        """The dogs' perception of every episode at the current step (computed once per step)."""
        if self._observed_at != self.t:
            self._perceive(self.rng)
            self._observed_at = self.t
        observation = self.last_observation
        assert observation is not None
        return observation

    @property
    def last_observation(self) -> Observation | None:
        """The most recent perception (of this step or the one before), computed by nobody
        but ``observe``; None before the first. Reading it draws no random numbers."""
        if self._observed_at < 0:
            return None
        return Observation(
            perceived=self._perceived,
            gcm=self._gcm,
            furthest=self._far,
            d_gcm_goal=self._d_goal,
            d_far_gcm=self._d_far,
            dogs=self.pos[:, self.n_sheep :],
            goal=np.asarray(self.scenario.goal, dtype=float),
            f_n=self.scenario.f_n,
            r_a=self.scenario.model.r_a,
            diagonal=self.scenario.diagonal,
            active=self.active,
            step=self._observed_at,
        )

    def step(self, decision: Decision | np.ndarray) -> None:
        """Advance every active episode by one step under the given behaviours."""
        if not self.active.any():
            return
        while self._pending and self._pending[0].appear_at <= self.t:
            self.add_obstacle(self._pending.pop(0))
        self.observe()
        if isinstance(decision, Decision):
            behaviour, collect = decision.behaviour, decision.collect_index
        else:
            behaviour, collect = decision, None
        behaviour = np.asarray(behaviour)
        if behaviour.shape != (self.n_episodes, self.n_dogs):
            raise ValueError(
                f"behaviour: expected shape {(self.n_episodes, self.n_dogs)}, got {behaviour.shape}"
            )
        if np.any((behaviour < 0) | (behaviour > 2)):
            raise ValueError("behaviour: values must be 0 (drive), 1 (collect) or 2 (rest)")
        # Finished episodes keep the behaviour they ended with.
        self.behaviour[self.active] = behaviour[self.active]
        collect_index = self._far if collect is None else np.asarray(collect, dtype=np.int64)
        self._act(self.behaviour, collect_index, self.heading, self.rng)
        g = self._geometry
        kernels.plan_physics(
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
        prev_dogs = self.pos[:, self.n_sheep :].copy()
        running = np.flatnonzero(self.active).tolist()
        substeps, trial = self._substeps.tolist(), self._trial.tolist()
        for episode in running:
            self._io[episode].advance(substeps[episode], trial[episode])
        self._read_positions(running)
        self._moved[:] = False
        if kernels.enforce_bounds(
            self.pos,
            self.n_sheep,
            self.n_dogs,
            self.params,
            self.active,
            g["outline_verts"],
            g["outline_start"],
            g["circles"],
            self._moved,
        ):
            for episode, b in zip(*np.nonzero(self._moved), strict=True):
                body = self._bodies[episode][b]
                body.position = (float(self.pos[episode, b, 0]), float(self.pos[episode, b, 1]))
            for episode in np.unique(np.nonzero(self._moved)[0]):
                self._read_positions([episode])
        self.t += 1
        self.steps[running] += 1
        kernels.account(
            self.pos,
            prev_dogs,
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
        )
        self.active &= ~self.success & (self.steps < self.scenario.max_steps)

    def set_state(
        self,
        episode: int,
        *,
        sheep: np.ndarray | None = None,
        dogs: np.ndarray | None = None,
        heading: np.ndarray | None = None,
    ) -> None:
        """Place the bodies of one episode by hand (between steps), e.g. to build a test case.

        Velocities are zeroed; the next step starts from these positions.
        """
        nb = self.n_sheep + self.n_dogs
        bodies = self._bodies[episode]
        for values, offset, count, name in (
            (sheep, 0, self.n_sheep, "sheep"),
            (dogs, self.n_sheep, self.n_dogs, "dogs"),
        ):
            if values is None:
                continue
            arr = np.asarray(values, dtype=float)
            if arr.shape != (count, 2) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: expected {count} finite (x, y) positions")
            for i, p in enumerate(arr):
                body = bodies[offset + i]
                body.position = (float(p[0]), float(p[1]))
                body.velocity = (0.0, 0.0)
        if heading is not None:
            h = np.asarray(heading, dtype=float)
            if h.shape != (self.n_sheep, 2):
                raise ValueError(f"heading: expected shape {(self.n_sheep, 2)}")
            self.heading[episode] = h
        self._read_positions([episode])
        assert self.pos.shape[1] == nb
        self._observed_at = -1

    # ------------------------------------------------------------------ read-out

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

    def metrics(self) -> list[EpisodeMetrics]:
        goal = np.asarray(self.scenario.goal)
        out = []
        for k, seed in enumerate(self.seeds):
            sheep = self.pos[k, : self.n_sheep]
            gcm = sheep.mean(axis=0)
            steps = int(self.steps[k])
            out.append(
                EpisodeMetrics(
                    seed=seed,
                    success=bool(self.success[k]),
                    steps=steps,
                    final_gcm_goal=float(np.linalg.norm(gcm - goal)),
                    mean_sheep_goal=float(np.linalg.norm(sheep - goal, axis=1).mean()),
                    mean_gcm_goal=float(self.gcm_sum[k] / steps)
                    if steps
                    else float(np.linalg.norm(gcm - goal)),
                    drive=int(self.counts[k, DRIVE]),
                    collect=int(self.counts[k, COLLECT]),
                    rest=int(self.counts[k, REST]),
                    switches=int(self.switches[k]),
                    dog_path=float(self.path[k]),
                )
            )
        return out


# ---------------------------------------------------------------------- planner geometry


def _empty_geometry() -> dict[str, np.ndarray]:
    return {
        "verts": np.zeros((0, 2)),
        "piece_start": np.zeros(1, dtype=np.int64),
        "circles": np.zeros((0, 3)),
        "outline_verts": np.zeros((0, 2)),
        "outline_start": np.zeros(1, dtype=np.int64),
        "nodes": np.zeros((0, 2)),
        "vis": np.zeros((0, 0), dtype=np.bool_),
    }


def _planner_geometry(obstacles: Sequence[Obstacle], scenario: Scenario) -> dict[str, np.ndarray]:
    """Convex pieces, outlines and visibility-graph way-points for the dog's planner."""
    if not obstacles:
        return _empty_geometry()
    clearance = scenario.model.dog_radius
    offset = clearance + CLEARANCE_MARGIN
    verts, piece_start = [], [0]
    outline, outline_start = [], [0]
    circles, nodes = [], []
    for obstacle in obstacles:
        if isinstance(obstacle, CircleObstacle):
            circles.append((*obstacle.center, obstacle.radius))
            ring = (obstacle.radius + offset) / math.cos(math.pi / CIRCLE_NODES) + 0.01
            for q in range(CIRCLE_NODES):
                a = 2.0 * math.pi * (q + 0.5) / CIRCLE_NODES
                nodes.append(
                    (
                        obstacle.center[0] + ring * math.cos(a),
                        obstacle.center[1] + ring * math.sin(a),
                    )
                )
            continue
        for piece in obstacle.convex_pieces():
            verts.extend(piece)
            piece_start.append(len(verts))
        pts = np.asarray(obstacle.points)
        outline.extend(obstacle.points)
        outline_start.append(len(outline))
        count = len(pts)
        for v in range(count):
            prev, cur, nxt = pts[v - 1], pts[v], pts[(v + 1) % count]
            e1, e2 = cur - prev, nxt - cur
            if e1[0] * e2[1] - e1[1] * e2[0] <= 0:  # reflex corner: no use as a way-point
                continue
            n1 = np.array([e1[1], -e1[0]]) / np.linalg.norm(e1)
            n2 = np.array([e2[1], -e2[0]]) / np.linalg.norm(e2)
            bis = n1 + n2
            bis /= np.linalg.norm(bis)
            cos_half = max(float(np.dot(bis, n1)), 0.2)
            nodes.append(tuple(cur + bis * (offset / cos_half + 0.01)))
    size = scenario.paddock_size
    r = clearance
    keep = []
    for node in nodes:
        p = np.asarray(node)
        if not (r <= p[0] <= size - r and r <= p[1] <= size - r):
            continue
        if any(o.contains(p, clearance) for o in obstacles):
            continue
        keep.append(node)
    geometry = {
        "verts": np.asarray(verts, dtype=float).reshape(-1, 2),
        "piece_start": np.asarray(piece_start, dtype=np.int64),
        "circles": np.asarray(circles, dtype=float).reshape(-1, 3),
        "outline_verts": np.asarray(outline, dtype=float).reshape(-1, 2),
        "outline_start": np.asarray(outline_start, dtype=np.int64),
        "nodes": np.asarray(keep, dtype=float).reshape(-1, 2),
    }
    geometry["vis"] = kernels.visibility(
        geometry["nodes"],
        geometry["verts"],
        geometry["piece_start"],
        geometry["circles"],
        clearance,
    )
    return geometry


def _nearest_exterior(obstacle: Obstacle, p: np.ndarray, clearance: float) -> np.ndarray:
    """Nearest point at least ``clearance`` outside the obstacle."""
    if isinstance(obstacle, CircleObstacle):
        c = np.asarray(obstacle.center)
        d = p - c
        norm = float(np.linalg.norm(d))
        u = d / norm if norm > 0 else np.array([1.0, 0.0])
        return c + u * (obstacle.radius + clearance)
    assert isinstance(obstacle, PolygonObstacle)
    pts = np.asarray(obstacle.points)
    a, b = pts, np.roll(pts, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    nearest = a + t[:, None] * ab
    i = int(np.argmin(np.linalg.norm(nearest - p, axis=1)))
    edge = ab[i] / np.linalg.norm(ab[i])
    outward = np.array([edge[1], -edge[0]])  # counter-clockwise outline: right normal is out
    return nearest[i] + outward * clearance
