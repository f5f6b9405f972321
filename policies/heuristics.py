"""Hand-written dog policies: Strombom's switch, our reading of CAD-SHEEP, constants."""

from __future__ import annotations

import numpy as np

from shepherd2d.observation import COLLECT, DRIVE, REST, Decision, Observation


class StrombomPolicy:
    """Collect the furthest sheep while it is beyond f_N of the GCM, else drive (Eq. 1)."""

    name = "strombom"

    def __call__(self, obs: Observation) -> Decision:
        behaviour = np.where(obs.d_far_gcm > obs.f_n, COLLECT, DRIVE)
        return Decision(behaviour=behaviour, collect_index=obs.furthest)


class CadSheepPolicy:
    """Our reading of CAD-SHEEP: a goal-aware collect.

    A straggler (a sheep beyond f_N of the GCM) that lies *on the way* -- closer to the
    goal than the GCM, ahead of the GCM along GCM->goal and within f_N of that line --
    will be swept up by driving, so it is ignored.  The dog collects the straggler
    furthest from the GCM among the rest, and drives when none is left.
    """

    name = "cadsheep"

    def __call__(self, obs: Observation) -> Decision:
        rel = obs.perceived - obs.gcm[:, :, None, :]  # (K, M, N, 2)
        dist = np.linalg.norm(rel, axis=-1)
        to_goal = obs.goal[None, None, :] - obs.gcm  # (K, M, 2)
        norm = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        axis = np.divide(to_goal, norm, out=np.zeros_like(to_goal), where=norm > 0)
        along = np.einsum("kmnd,kmd->kmn", rel, axis)
        across = np.abs(rel[..., 0] * axis[:, :, None, 1] - rel[..., 1] * axis[:, :, None, 0])
        sheep_goal = np.linalg.norm(obs.perceived - obs.goal, axis=-1)
        on_the_way = (along > 0) & (across <= obs.f_n) & (sheep_goal < norm)
        candidate = (dist > obs.f_n) & ~on_the_way
        score = np.where(candidate, dist, -1.0)
        behaviour = np.where(candidate.any(axis=-1), COLLECT, DRIVE)
        return Decision(behaviour=behaviour, collect_index=score.argmax(axis=-1))


class ConstantPolicy:
    """Always the same behaviour (a baseline)."""

    def __init__(self, behaviour: int, name: str) -> None:
        self.behaviour = behaviour
        self.name = name

    def __call__(self, obs: Observation) -> Decision:
        return Decision(
            behaviour=np.full(obs.d_far_gcm.shape, self.behaviour, dtype=np.int64),
            collect_index=obs.furthest,
        )


def constant(name: str) -> ConstantPolicy:
    return ConstantPolicy({"drive": DRIVE, "collect": COLLECT, "rest": REST}[name], name)
