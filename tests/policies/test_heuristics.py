"""Heuristic policies on hand-built observations."""

from __future__ import annotations

import numpy as np
import pytest

from policies import PolicyError, get_policy
from shepherd2d.observation import COLLECT, DRIVE, REST, Observation


def _obs(sheep: np.ndarray, goal=(0.0, 0.0), f_n=14.74) -> Observation:
    perceived = np.asarray(sheep, dtype=float)[None, None]
    gcm = perceived.mean(axis=2)
    dist = np.linalg.norm(perceived - gcm[:, :, None], axis=-1)
    return Observation(
        perceived=perceived,
        gcm=gcm,
        furthest=dist.argmax(axis=-1),
        d_gcm_goal=np.linalg.norm(gcm - np.asarray(goal), axis=-1),
        d_far_gcm=dist.max(axis=-1),
        dogs=np.zeros((1, 1, 2)),
        goal=np.asarray(goal, dtype=float),
        f_n=f_n,
        r_a=2.0,
        diagonal=707.1,
        active=np.ones(1, dtype=bool),
        step=0,
    )


def _flock_with(stragglers):
    rng = np.random.default_rng(0)
    core = rng.uniform(195, 205, size=(18, 2))
    return np.vstack([core, stragglers])


def test_strombom_collects_the_furthest_sheep_beyond_f_n():
    sheep = _flock_with([[160.0, 160.0], [232.0, 226.0]])
    obs = _obs(sheep)
    decision = get_policy("strombom")(obs)
    assert decision.behaviour[0, 0] == COLLECT
    assert decision.collect_index[0, 0] == 18  # the one towards the goal is furthest


def test_cadsheep_skips_the_straggler_on_the_way_to_the_goal():
    sheep = _flock_with([[160.0, 160.0], [232.0, 226.0]])
    obs = _obs(sheep)
    strombom = get_policy("strombom")(obs)
    cad = get_policy("cadsheep")(obs)
    assert cad.behaviour[0, 0] == COLLECT
    assert cad.collect_index[0, 0] == 19 != strombom.collect_index[0, 0]


def test_cadsheep_drives_when_only_on_the_way_stragglers_remain():
    obs = _obs(_flock_with([[160.0, 160.0], [165.0, 158.0]]))
    assert get_policy("strombom")(obs).behaviour[0, 0] == COLLECT
    assert get_policy("cadsheep")(obs).behaviour[0, 0] == DRIVE


def test_clustered_flock_is_driven():
    obs = _obs(_flock_with([[201.0, 201.0], [199.0, 203.0]]))
    assert get_policy("strombom")(obs).behaviour[0, 0] == DRIVE
    assert get_policy("cadsheep")(obs).behaviour[0, 0] == DRIVE


@pytest.mark.parametrize(("name", "code"), [("drive", DRIVE), ("collect", COLLECT), ("rest", REST)])
def test_constant_policies(name, code):
    obs = _obs(_flock_with([[160.0, 160.0], [232.0, 226.0]]))
    assert get_policy(name)(obs).behaviour[0, 0] == code


def test_unknown_policy_is_one_line_error():
    with pytest.raises(PolicyError, match="unknown policy 'sheepdog'"):
        get_policy("sheepdog")
