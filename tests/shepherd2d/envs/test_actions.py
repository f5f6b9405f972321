"""The envs' ``action=`` option: ``"select"`` (the paper's ``Discrete(3)``), ``"parametric"``
(``Box(-1, 1, (5,))``: scores, drive angle, collect choice) and ``"velocity"``
(``Box(-1, 1, (2,))``: direct control).

The API checkers for every (observation, action) pair of the single and PettingZoo envs;
the vector env against K single envs and the PettingZoo env with one dog against the
single env, step by step, in each mode; the mappings computed by hand (against a bare
World stepped with the decision they should give); holds; copies; bad actions of every
kind refused in one line with the env unchanged, and a seeded fuzz of them; a tiny PPO
run on each Box action space.
"""

from __future__ import annotations

import copy
import pickle
import warnings
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from pettingzoo.test import parallel_api_test

import shepherd2d.envs.single as single_module
from shepherd2d import ShepherdEnv, ShepherdParallelEnv, ShepherdVectorEnv, snapshot
from shepherd2d.envs.core import (
    ACTION_MODES,
    OBSERVATIONS,
    collect_rank,
    parametric_behaviour,
    velocity_decision,
)
from shepherd2d.observation import COLLECT, DRIVE, FLOCK_SHEEP, REST, Decision
from shepherd2d.world import World

BOX_MODES = ("parametric", "velocity")
SIZE = {"parametric": 5, "velocity": 2}


def random_actions(mode: str, rng: np.random.Generator, count: int | None = None) -> Any:
    """Valid actions of ``mode``: one (``count=None``) or a (count, ...) batch; Box actions
    float32 as a learner's, with exact zeros and corners of the square mixed in."""
    shape = () if count is None else (count,)
    if mode == "select":
        codes = rng.integers(0, 3, size=shape)
        return int(codes) if count is None else codes
    values = rng.uniform(-1.0, 1.0, size=(*shape, SIZE[mode])).astype(np.float32)
    roll = rng.random(size=shape)
    values[roll < 0.15] = 0.0
    values[(roll >= 0.15) & (roll < 0.3)] = np.sign(values[(roll >= 0.15) & (roll < 0.3)])
    return values


def world_state(env: Any) -> tuple:
    world = env.unwrapped.world
    return (
        world.t,
        world.pos.tobytes(),
        world.heading.tobytes(),
        world.rng.tobytes(),
        world.steps.tobytes(),
        world.counts.tobytes(),
    )


# ---------------------------------------------------------------------- the API checkers


@pytest.mark.parametrize("action", ACTION_MODES)
@pytest.mark.parametrize("observation", OBSERVATIONS)
def test_check_env_passes_for_every_combination(observation, action):
    env = ShepherdEnv(observation=observation, action=action, max_steps=40, perception_noise=0.3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize(
    "options",
    [
        {"action": "parametric", "decision_interval": 4, "reward": "shaped"},
        {"action": "velocity", "decision_interval": 3, "observation": "flock"},
        {"action": "select", "decision_interval": 2, "reward": "shaped", "observation": "flock"},
    ],
    ids=str,
)
def test_check_env_passes_with_holds_and_shaping(options):
    check_env(ShepherdEnv(max_steps=40, **options), skip_render_check=True)


@pytest.mark.parametrize("action", ACTION_MODES)
@pytest.mark.parametrize("observation", OBSERVATIONS)
def test_parallel_api_test_passes_for_every_combination(observation, action):
    env = ShepherdParallelEnv(3, observation=observation, action=action, max_steps=30)
    parallel_api_test(env, num_cycles=40)
    assert env.action_space("dog_0") == ShepherdEnv(action=action).action_space


def test_the_spaces():
    assert ShepherdEnv().action_space == spaces.Discrete(3)
    assert ShepherdEnv(action="select").action_space == spaces.Discrete(3)
    for mode, n in SIZE.items():
        want = spaces.Box(-1.0, 1.0, (n,), np.float32)
        assert ShepherdEnv(action=mode).action_space == want
        assert ShepherdVectorEnv(3, action=mode).single_action_space == want
        assert ShepherdVectorEnv(3, action=mode).action_space == spaces.Box(
            -1.0, 1.0, (3, n), np.float32
        )
        assert ShepherdParallelEnv(2, action=mode).action_space("dog_1") == want


# ---------------------------------------------------------------------- one MDP three ways


def _compare_vector_with_singles(
    options: dict[str, Any], seed: int, steps: int, mode: AutoresetMode = AutoresetMode.NEXT_STEP
) -> int:
    k = 3
    kw = {"max_steps": 30, "n_sheep": 4, "goal_radius": 150.0, "perception_noise": 0.4, **options}
    vec = ShepherdVectorEnv(k, autoreset_mode=mode, **kw)
    sync = SyncVectorEnv([lambda: ShepherdEnv(**kw) for _ in range(k)], autoreset_mode=mode)
    assert vec.single_action_space == sync.single_action_space
    assert vec.single_observation_space == sync.single_observation_space
    a, _ = vec.reset(seed=seed)
    b, _ = sync.reset(seed=seed)
    assert np.array_equal(a, b)
    rng = np.random.default_rng(seed)
    ends = 0
    for t in range(steps):
        act = random_actions(vec.options.action, rng, k)
        got, want = vec.step(act), sync.step(act)
        for x, y in zip(got[:4], want[:4], strict=True):
            assert np.array_equal(x, y), t
        if "_steps" in want[4]:  # SyncVectorEnv has none for a sub-env that restarts
            shown = want[4]["_steps"]
            assert np.array_equal(got[4]["steps"][shown], want[4]["steps"][shown]), t
        ends += int((got[2] | got[3]).sum())
    return ends


@pytest.mark.parametrize(
    "options",
    [
        {"action": "select", "observation": "flock"},
        {"action": "parametric"},
        {"action": "parametric", "observation": "flock", "decision_interval": 4},
        {"action": "velocity", "observation": "rich"},
        {"action": "velocity", "observation": "flock", "reward": "shaped", "decision_interval": 3},
    ],
    ids=str,
)
def test_the_vector_env_is_k_single_envs_in_each_action_mode(options):
    # the budget of 30 world steps makes every sub-env end and restart (NEXT_STEP) at least once
    interval = options.get("decision_interval", 1)
    assert _compare_vector_with_singles(options, seed=5, steps=80 // interval + 10) >= 3


@pytest.mark.parametrize("action", BOX_MODES)
def test_the_vector_env_is_k_single_envs_with_same_step_autoreset(action):
    options = {"action": action, "observation": "flock"}
    assert _compare_vector_with_singles(options, 8, 70, AutoresetMode.SAME_STEP) >= 3


@pytest.mark.parametrize("action", ACTION_MODES)
def test_one_dog_in_the_pettingzoo_env_is_the_single_env(action):
    kw = {"max_steps": 60, "perception_noise": 0.3, "observation": "flock", "action": action}
    par = ShepherdParallelEnv(1, **kw)
    single = ShepherdEnv(**kw)
    assert par.observation_space("dog_0") == single.observation_space
    a, _ = par.reset(seed=4)
    b, _ = single.reset(seed=4)
    assert np.array_equal(a["dog_0"], b)
    rng = np.random.default_rng(2)
    while par.agents:
        act = random_actions(action, rng)
        o1, r1, t1, u1, i1 = par.step({"dog_0": act})
        o2, r2, t2, u2, i2 = single.step(act)
        assert np.array_equal(o1["dog_0"], o2) and r1["dog_0"] == r2
        assert (t1["dog_0"], u1["dog_0"]) == (t2, u2)
        assert i1["dog_0"]["behaviour"] == i2["behaviour"]
    assert i1["dog_0"]["metrics"] == i2["metrics"]


def test_select_given_explicitly_is_the_default_env_bit_for_bit():
    a, b = (
        ShepherdEnv(noise=0.4, max_steps=60),
        ShepherdEnv(noise=0.4, max_steps=60, action="select"),
    )
    assert a.options == b.options
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    assert np.array_equal(oa, ob)
    for act in np.random.default_rng(0).integers(0, 3, 60):
        ra, rb = a.step(int(act)), b.step(int(act))
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]


def test_parametric_with_strombom_s_parameters_is_the_select_mdp():
    """Angle 0 (Strombom's driving point) and collect choice -1 (the furthest perceived
    sheep): the parametric env steps exactly as the select env, under perception noise."""
    kw = {"noise": 0.4, "perception_noise": 0.5, "max_steps": 150}
    select, parametric = ShepherdEnv(**kw), ShepherdEnv(action="parametric", **kw)
    select.reset(seed=6)
    parametric.reset(seed=6)
    rng = np.random.default_rng(6)
    for _ in range(150):
        code = int(rng.integers(0, 3))
        scores = np.full(3, -0.5)
        scores[code] = float(rng.uniform(-0.4, 1.0))
        want = select.step(code)
        got = parametric.step(np.array([*scores, 0.0, -1.0], dtype=np.float32))
        assert got[1:4] == want[1:4] and got[4] == want[4]
        assert np.array_equal(parametric.world.pos, select.world.pos)
        if got[2] or got[3]:
            break


# ---------------------------------------------------------------------- the mappings by hand


def test_the_behaviour_is_the_argmax_of_the_scores_ties_to_the_lower_code():
    cases = [
        ((0.1, 0.9, -1.0), COLLECT),
        ((0.5, 0.5, 0.5), DRIVE),
        ((-1.0, 0.3, 0.3), COLLECT),
        ((-1.0, -1.0, 1.0), REST),
        ((-1.0, -1.0, -1.0), DRIVE),
        ((0.2, -0.7, 0.2), DRIVE),
    ]
    actions = np.array([[[*s, 0.0, 0.0]] for s, _ in cases])
    assert parametric_behaviour(actions)[:, 0].tolist() == [code for _, code in cases]


def test_the_collect_choice_names_a_rank_in_equal_slices():
    assert FLOCK_SHEEP == 5
    choice = np.array([-1.0, -0.61, -0.6, -0.2, 0.0, 0.19, 0.2, 0.59, 0.6, 0.99, 1.0])
    assert collect_rank(choice).tolist() == [0, 0, 1, 2, 2, 2, 3, 3, 4, 4, 4]


SHEEP = np.array(
    [  # GCM (250, 250); distances 30, 12, 4, 40, 20, 28.6: ranked 3, 0, 5, 4, 1, 2
        [280.0, 250.0],
        [250.0, 238.0],
        [246.0, 250.0],
        [250.0, 290.0],
        [230.0, 250.0],
        [244.0, 222.0],
    ]
)


def _hand_placed(action: str, **kw: Any) -> tuple[ShepherdEnv, World]:
    """An env and a bare world of the same episode, the flock :data:`SHEEP` placed by hand
    in both, the dog south of it; the bare world made the env's calls (its perception)."""
    env = ShepherdEnv(action=action, n_sheep=len(SHEEP), goal=(250.0, 480.0), **kw)
    _, info = env.reset(seed=1)
    world = World(env.scenario, [info["seed"]])
    world.observe()
    dog = np.array([[250.0, 150.0]])
    for w in (env.world, world):
        w.set_state(0, sheep=SHEEP, dogs=dog)
    return env, world


def test_the_hand_placed_flock_s_ranking():
    gcm = SHEEP.mean(axis=0)
    assert gcm.tolist() == pytest.approx([250.0, 250.0])
    r = np.hypot(*(SHEEP - gcm).T)
    assert sorted(range(len(SHEEP)), key=lambda i: -r[i]) == [3, 0, 5, 4, 1, 2]


@pytest.mark.parametrize(("choice", "sheep"), [(-1.0, 3), (-0.5, 0), (0.0, 5), (0.3, 4), (1.0, 1)])
def test_a_collect_choice_fetches_that_ranked_perceived_sheep(choice, sheep):
    env, world = _hand_placed("parametric")
    _, _, _, _, info = env.step(np.array([0.1, 0.9, -1.0, 0.0, choice], dtype=np.float32))
    assert info["behaviour"] == "collect" and env.world.behaviour[0, 0] == COLLECT
    world.step(Decision(behaviour=np.array([[COLLECT]]), collect_index=np.array([[sheep]])))
    assert np.array_equal(env.world.pos, world.pos)
    assert np.array_equal(env.world.target, world.target)
    # where it went: behind that sheep, on the line from the GCM
    aim = env.world.target[0, 0] - SHEEP[sheep]
    out = SHEEP[sheep] - SHEEP.mean(axis=0)
    assert aim @ out / (np.linalg.norm(aim) * np.linalg.norm(out)) == pytest.approx(1.0)


def test_collect_choice_minus_one_is_the_select_env_s_collect():
    env, _ = _hand_placed("parametric")
    select, _ = _hand_placed("select")
    env.step([-1.0, 0.5, 0.0, 0.7, -1.0])
    select.step(COLLECT)
    assert np.array_equal(env.world.pos, select.world.pos)


@pytest.mark.parametrize("a", [1.0, -1.0, 0.5])
def test_the_drive_angle_turns_the_driving_point_round_the_flock(a):
    env, world = _hand_placed("parametric")
    _, _, _, _, info = env.step([0.9, 0.0, -1.0, a, 0.3])
    assert info["behaviour"] == "drive"
    world.step(Decision(behaviour=np.array([[DRIVE]]), drive_angle=np.array([[a * np.pi / 2]])))
    assert np.array_equal(env.world.pos, world.pos)
    gcm = SHEEP.mean(axis=0)
    behind = (gcm - np.array(env.scenario.goal)) / np.linalg.norm(gcm - env.scenario.goal)
    point = env.world.target[0, 0] - gcm
    assert behind.tolist() == pytest.approx([0.0, -1.0])  # the goal is north of the flock
    turned = np.arctan2(point[1], point[0]) - np.arctan2(behind[1], behind[0])
    assert (turned + np.pi) % (2 * np.pi) - np.pi == pytest.approx(a * np.pi / 2)
    if a == 1.0:  # a quarter turn anticlockwise from behind (south): east of the flock
        assert point[0] > 0 and point[1] == pytest.approx(0.0, abs=1e-9)


def test_the_drive_angle_zero_is_strombom_s_point():
    env, world = _hand_placed("parametric")
    env.step([0.9, 0.0, -1.0, 0.0, 0.3])
    world.step(Decision(behaviour=np.array([[DRIVE]])))
    assert np.array_equal(env.world.pos, world.pos)


def test_two_dogs_choose_their_own_sheep_and_angles():
    env = ShepherdParallelEnv(2, action="parametric", n_sheep=len(SHEEP), goal=(250.0, 480.0))
    _, infos = env.reset(seed=1)
    world = World(env.scenario, [infos["dog_0"]["seed"]])
    world.observe()
    dogs = np.array([[250.0, 150.0], [350.0, 150.0]])
    for w in (env.world, world):
        w.set_state(0, sheep=SHEEP, dogs=dogs)
    _, _, _, _, infos = env.step(
        {"dog_0": [-1.0, 1.0, -1.0, 0.0, 1.0], "dog_1": [1.0, -1.0, -1.0, -1.0, 0.0]}
    )
    assert [infos[a]["behaviour"] for a in ("dog_0", "dog_1")] == ["collect", "drive"]
    world.step(
        Decision(
            behaviour=np.array([[COLLECT, DRIVE]]),
            collect_index=np.array([[1, 0]]),  # dog_0: rank 4 (sheep 1); dog_1 collects not
            drive_angle=np.array([[0.0, -np.pi / 2]]),
        )
    )
    assert np.array_equal(env.world.pos, world.pos)


def test_a_velocity_moves_the_dog_by_the_physics_alone():
    env = ShepherdEnv(action="velocity", n_sheep=3, max_steps=100)
    env.reset(seed=0)
    far_away = np.array([[450.0, 450.0], [452.0, 450.0], [450.0, 452.0]])  # beyond r_s
    env.world.set_state(0, sheep=far_away, dogs=np.array([[100.0, 150.0]]))
    start = env.world.dogs[0, 0].copy()
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        assert info["behaviour"] == "drive"
    moved = env.world.dogs[0, 0] - start
    assert moved == pytest.approx([10 * env.scenario.model.delta_s, 0.0], abs=1e-9)
    _, _, _, _, info = env.step([0.0, 0.0])
    assert info["behaviour"] == "rest" and env.world.behaviour[0, 0] == REST
    assert np.array_equal(env.world.dogs[0, 0], start + moved)


def test_a_velocity_of_the_square_s_corner_is_scaled_to_top_speed():
    env = ShepherdEnv(action="velocity", n_sheep=3, max_steps=100)
    env.reset(seed=0)
    far_away = np.array([[450.0, 450.0], [452.0, 450.0], [450.0, 452.0]])
    env.world.set_state(0, sheep=far_away, dogs=np.array([[100.0, 150.0]]))
    start = env.world.dogs[0, 0].copy()
    env.step([-1.0, 1.0])  # length sqrt(2): walked at length 1
    step = env.world.dogs[0, 0] - start
    delta_s = env.scenario.model.delta_s
    assert step == pytest.approx([-delta_s / np.sqrt(2), delta_s / np.sqrt(2)], abs=1e-9)
    decision = velocity_decision(np.array([[[0.6, 0.8], [1.0, 1.0], [0.3, -0.4], [0.0, -0.0]]]))
    half = 1 / np.sqrt(2)
    want = np.array([[0.6, 0.8], [half, half], [0.3, -0.4], [0.0, 0.0]])
    assert decision.velocity[0] == pytest.approx(want, abs=1e-15)
    assert decision.behaviour[0].tolist() == [DRIVE, DRIVE, DRIVE, REST]


def test_a_velocity_into_a_wall_stops_at_the_wall():
    env = ShepherdEnv(action="velocity", n_sheep=3, max_steps=100)
    env.reset(seed=0)
    size, radius = env.scenario.paddock_size, env.scenario.model.dog_radius
    far_away = np.array([[250.0, 450.0], [252.0, 450.0], [250.0, 452.0]])
    env.world.set_state(0, sheep=far_away, dogs=np.array([[size - 5.0, 150.0]]))
    for _ in range(20):
        env.step([1.0, 0.0])
        x, y = env.world.dogs[0, 0]
        assert x <= size - radius + 1e-9 and y == pytest.approx(150.0)
    assert x == pytest.approx(size - radius, abs=1e-6)  # at the wall, not short of it
    for _ in range(5):  # along the wall it slides on
        env.step([1.0, 1.0])
    assert env.world.dogs[0, 0, 0] <= size - radius + 1e-9
    assert env.world.dogs[0, 0, 1] > 150.0 + 5 * env.scenario.model.delta_s * 0.6


# ---------------------------------------------------------------------- holds and copies


@pytest.mark.parametrize("mode", BOX_MODES)
def test_decision_interval_holds_a_box_action(mode):
    held = ShepherdEnv(action=mode, decision_interval=3, max_steps=10, perception_noise=0.3)
    plain = ShepherdEnv(action=mode, max_steps=10, perception_noise=0.3)
    held.reset(seed=2)
    plain.reset(seed=2)
    rng = np.random.default_rng(1)
    for expected_steps in (3, 6, 9):
        act = random_actions(mode, rng)
        _, reward, _, _, info = held.step(act)
        rewards = [plain.step(act)[1] for _ in range(3)]
        assert info["steps"] == expected_steps
        assert reward == (rewards[0] + rewards[1]) + rewards[2]
        assert np.array_equal(held.world.pos, plain.world.pos)
    act = random_actions(mode, rng)
    _, reward, _, trunc, info = held.step(act)  # the budget cuts the last hold to one step
    assert info["steps"] == 10 and trunc and reward == plain.step(act)[1]


def test_a_held_velocity_walks_k_steps():
    env = ShepherdEnv(action="velocity", decision_interval=10, n_sheep=3, max_steps=100)
    env.reset(seed=0)
    far_away = np.array([[450.0, 450.0], [452.0, 450.0], [450.0, 452.0]])
    env.world.set_state(0, sheep=far_away, dogs=np.array([[100.0, 150.0]]))
    _, _, _, _, info = env.step([0.0, -1.0])
    assert info["steps"] == 10
    assert env.world.dogs[0, 0].tolist() == pytest.approx(
        [100.0, 150.0 - 10 * env.scenario.model.delta_s], abs=1e-9
    )


@pytest.mark.parametrize("replay", [False, True])
@pytest.mark.parametrize("mode", BOX_MODES)
def test_single_env_copies_and_states_carry_box_actions(monkeypatch, mode, replay):
    if replay:
        monkeypatch.setattr(single_module, "snapshot_support", lambda: (False, "off"))
    env = ShepherdEnv(action=mode, decision_interval=2, noise=0.3, max_steps=200)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(15):
        env.step(random_actions(mode, rng))
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    if not replay:
        state = env.get_state()
    future = [random_actions(mode, rng) for _ in range(10)]
    want = [env.step(a)[:4] for a in future]
    if not replay:
        env.set_state(state)
        twins.append(env)
    for twin in twins:
        for a, w in zip(future, want, strict=True):
            got = twin.step(a)[:4]
            assert np.array_equal(got[0], w[0]) and got[1:] == w[1:]


@pytest.mark.parametrize("replay", [False, True])
@pytest.mark.parametrize("mode", BOX_MODES)
def test_vector_and_parallel_copies_carry_box_actions(monkeypatch, mode, replay):
    if replay:
        monkeypatch.setattr(snapshot, "snapshot_support", lambda: (False, "off for the test"))
    rng = np.random.default_rng(4)
    vec = ShepherdVectorEnv(2, action=mode, noise=0.3, max_steps=25)
    par = ShepherdParallelEnv(2, action=mode, noise=0.3, max_steps=200)
    vec.reset(seed=1)
    par.reset(seed=1)
    for _ in range(30):  # the vector env's episodes end and restart
        vec.step(random_actions(mode, rng, 2))
        par.step({a: random_actions(mode, rng) for a in par.agents})
    vec_twin, par_twin = pickle.loads(pickle.dumps(vec)), copy.deepcopy(par)
    for _ in range(10):
        act = random_actions(mode, rng, 2)
        got, want = vec_twin.step(act), vec.step(act)
        assert all(np.array_equal(x, y) for x, y in zip(got[:4], want[:4], strict=True))
        acts = {a: random_actions(mode, rng) for a in par.agents}
        got, want = par_twin.step(acts), par.step(acts)
        for x, y in zip(got[:4], want[:4], strict=True):
            assert all(np.array_equal(x[k], y[k]) for k in y)


# ---------------------------------------------------------------------- bad actions

PARAMETRIC_OK = [0.1, 0.9, -1.0, 0.0, -1.0]
BAD_BOX_ACTIONS = {
    "parametric": [
        (1, TypeError, r"^action: expected 5 floats in \[-1, 1\] \(score drive, .*got 1 \(int\)$"),
        (0.5, TypeError, r"got 0\.5 \(float\)$"),
        (None, TypeError, r"got None \(NoneType\)$"),
        ("0.1 0.9 -1 0 -1", TypeError, r"\(str\)$"),
        ({"drive": 1.0}, TypeError, r"\(dict\)$"),
        (np.zeros(5, dtype=np.int64), TypeError, r"of dtype int64$"),
        (np.ones(5, dtype=bool), TypeError, r"of dtype bool$"),
        (np.array(["1"] * 5), TypeError, r"of dtype <U1$"),
        (np.zeros(5, dtype=complex), TypeError, r"of dtype complex128$"),
        (np.zeros(5, dtype=object), TypeError, r"of dtype object$"),
        ([0.1, 0.9, -1.0, 0.0, 1], TypeError, r"holding 1 \(int\)$"),
        ([0.1, 0.9, True, 0.0, 1.0], TypeError, r"holding True \(bool\)$"),
        ([0.1, 0.9, "x", 0.0, 1.0], TypeError, r"holding 'x' \(str\)$"),
        (np.zeros(4), ValueError, r"of shape \(4,\)$"),
        (np.zeros(6, dtype=np.float32), ValueError, r"of shape \(6,\)$"),
        (np.zeros((1, 5)), ValueError, r"of shape \(1, 5\)$"),
        (np.float64(0.5), TypeError, r"got np\.float64\(0\.5\) \(float64\)$"),
        (np.array(0.5), ValueError, r"of shape \(\)$"),
        ([], ValueError, r"of shape \(0,\)$"),
        ([[0.1] * 5], ValueError, r"of shape \(1, 5\)$"),
        (
            np.array([0.0, 0.0, 0.0, 1.5, 0.0]),
            ValueError,
            r"^action: entry 3 \(drive angle\) is 1\.5, not a number in \[-1, 1\]$",
        ),
        ([0.0, np.nan, 0.0, 0.0, 0.0], ValueError, r"^action: entry 1 \(score collect\) is nan"),
        (
            np.array([0.0, 0.0, 0.0, 0.0, -np.inf], np.float32),
            ValueError,
            r"4 \(collect choice\) is -inf",
        ),
        (np.array([1.0001, 0, 0, 0, 0]), ValueError, r"entry 0 \(score drive\) is 1\.0001"),
        (  # just above 1 in its own dtype: refused, not rounded into the box
            np.nextafter(np.ones(5, dtype=np.longdouble), 2),
            ValueError,
            r"^action: entry 0 \(score drive\) is 1\.0+\d+, not",
        ),
    ],
    "velocity": [
        (0, TypeError, r"^action: expected 2 floats in \[-1, 1\] \(velocity x, velocity y\)"),
        (np.array([1, 0]), TypeError, r"of dtype int64$"),
        ((1, 0), TypeError, r"holding 1 \(int\)$"),
        (np.zeros(5), ValueError, r"of shape \(5,\)$"),
        (np.array([1.5, 0.0]), ValueError, r"^action: entry 0 \(velocity x\) is 1\.5, not a"),
        (np.array([0.0, -2.0], np.float16), ValueError, r"entry 1 \(velocity y\) is -2\.0"),
        ([np.nan, 0.0], ValueError, r"entry 0 \(velocity x\) is nan"),
    ],
}


@pytest.mark.parametrize(
    ("mode", "action", "error", "message"),
    [(m, *case) for m, cases in BAD_BOX_ACTIONS.items() for case in cases],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_bad_box_actions_are_one_line_and_change_nothing(mode, action, error, message):
    env = ShepherdEnv(action=mode, perception_noise=0.5)
    obs, _ = env.reset(seed=2)
    before = world_state(env)
    with pytest.raises(error, match=message) as refused:
        env.step(action)
    assert "\n" not in str(refused.value) and str(refused.value).startswith("action")
    assert world_state(env) == before and np.array_equal(env._obs(), obs)
    assert env._actions == []
    # the env goes on as if the refused action never came
    ref = ShepherdEnv(action=mode, perception_noise=0.5)
    ref.reset(seed=2)
    ok = PARAMETRIC_OK if mode == "parametric" else [0.3, -0.2]
    got, want = env.step(ok), ref.step(ok)
    assert np.array_equal(got[0], want[0]) and got[1:4] == want[1:4]


def test_a_select_env_refuses_a_box_action_and_a_box_env_an_int():
    env = ShepherdEnv()
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"^action: expected 0 \(drive\).* of dtype float32$"):
        env.step(np.zeros(5, dtype=np.float32))
    env = ShepherdEnv(action="velocity")
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"^action: expected 2 floats.*got 2 \(int\)$"):
        env.step(2)


@pytest.mark.parametrize(
    ("mode", "actions", "error", "message"),
    [
        ("parametric", np.zeros((3, 5), dtype=np.int64), TypeError, r"^actions: .* dtype int64$"),
        ("parametric", np.zeros((3, 5), dtype=bool), TypeError, r"dtype bool$"),
        ("parametric", np.zeros((3, 4)), ValueError, r"^actions: expected shape \(3, 5\), got"),
        ("parametric", np.zeros(5), ValueError, r"expected shape \(3, 5\), got \(5,\)$"),
        ("parametric", np.zeros(15), ValueError, r"expected shape \(3, 5\), got \(15,\)$"),
        ("parametric", [[0.0] * 5] * 2 + [[0.0] * 4], ValueError, r"got \(3,\)$"),
        ("parametric", [[0.0] * 5] * 2 + [[0.0, 1, 0.0, 0.0, 0.0]], TypeError, r"holding 1"),
        ("velocity", np.zeros((3, 2), dtype=np.int32), TypeError, r"dtype int32$"),
        ("velocity", "fast", TypeError, r"^actions: expected a \(3, 2\) float array"),
        ("velocity", np.zeros((2, 2)), ValueError, r"got \(2, 2\)$"),
        ("velocity", np.zeros((3, 1, 2)), ValueError, r"got \(3, 1, 2\)$"),
    ],
)
def test_the_vector_env_refuses_bad_batches_and_changes_nothing(mode, actions, error, message):
    env = ShepherdVectorEnv(3, action=mode)
    env.reset(seed=0)
    before = world_state(env)
    with pytest.raises(error, match=message) as refused:
        env.step(actions)
    assert "\n" not in str(refused.value) and world_state(env) == before


@pytest.mark.parametrize("mode", BOX_MODES)
def test_the_vector_env_names_the_row_of_a_value_outside_the_box(mode):
    env = ShepherdVectorEnv(3, action=mode)
    env.reset(seed=0)
    before = world_state(env)
    actions = np.zeros((3, SIZE[mode]), dtype=np.float32)
    actions[2, 1] = np.nan
    actions[1, 0] = -1.25
    entry = "score drive" if mode == "parametric" else "velocity x"
    with pytest.raises(ValueError, match=rf"^actions\[1\]: entry 0 \({entry}\) is -1\.25, not"):
        env.step(actions)
    actions[1, 0] = 0.0
    with pytest.raises(ValueError, match=r"^actions\[2\]: entry 1 .* is nan, not a number"):
        env.step(actions)
    assert world_state(env) == before
    actions[2, 1] = 1.0
    env.step(actions)  # and then a good one goes


@pytest.mark.parametrize(
    ("mode", "action", "error", "message"),
    [
        ("parametric", [0.0] * 4, ValueError, r"^actions\['dog_1'\]: expected 5 floats"),
        ("parametric", 1, TypeError, r"^actions\['dog_1'\]: expected 5 floats.*\(int\)$"),
        ("velocity", [2.0, 0.0], ValueError, r"^actions\['dog_1'\]: entry 0 \(velocity x\) is"),
        ("velocity", np.array([0, 1]), TypeError, r"^actions\['dog_1'\]: .*dtype int64$"),
    ],
)
def test_the_pettingzoo_env_names_the_agent_and_changes_nothing(mode, action, error, message):
    env = ShepherdParallelEnv(2, action=mode)
    env.reset(seed=0)
    before = world_state(env)
    ok = [0.0] * SIZE[mode]
    with pytest.raises(error, match=message):
        env.step({"dog_0": ok, "dog_1": action})
    assert world_state(env) == before
    env.step({"dog_0": ok, "dog_1": ok})


def _fuzz_candidate(rng: np.random.Generator, n: int) -> tuple[Any, bool]:
    """A random action for a Box of size ``n`` and whether it lies in the Box (decided
    here on its own terms: a float array or a flat list of floats, shape (n,), finite, in
    [-1, 1])."""
    kind = int(rng.integers(0, 8))
    shape = [(n,), (n,), (n,), (n - 1,), (n + 1,), (1, n), ()][int(rng.integers(0, 7))]
    values = rng.uniform(-1.0, 1.0, size=shape)
    if values.size and rng.random() < 0.3:  # one entry out of the box
        bad = [np.nan, np.inf, -np.inf, rng.uniform(1.0, 3.0), -rng.uniform(1.0, 3.0)]
        values.flat[int(rng.integers(0, values.size))] = bad[int(rng.integers(0, 5))]
    if kind <= 2:  # a float array of some float dtype
        array = values.astype([np.float16, np.float32, np.float64][kind])
        inside = bool(np.all(np.isfinite(array)) and np.all(np.abs(array) <= 1.0))
        return array, array.shape == (n,) and inside
    if kind == 3:  # a flat list of Python floats
        items = [float(v) for v in values.ravel()]
        inside = all(np.isfinite(v) and abs(v) <= 1.0 for v in items)
        return items, len(items) == n and inside
    if kind == 4:  # integers
        return np.round(np.nan_to_num(np.clip(values, -1, 1))).astype(np.int64), False
    if kind == 5:  # a list with an int or a bool in it
        items = [float(v) for v in np.clip(values.ravel(), -1, 1)] or [0.0]
        items[int(rng.integers(0, len(items)))] = [0, True, 1][int(rng.integers(0, 3))]
        return items, False
    if kind == 6:  # bools
        return values > 0, False
    return [None, "0.5", b"x", {"a": 1}, object(), 0.5, 1, np.float32(0.1)][
        int(rng.integers(0, 8))
    ], False


@pytest.mark.parametrize("mode", BOX_MODES)
def test_fuzz_box_actions_are_taken_or_refused_exactly_as_the_box_says(mode):
    rng = np.random.default_rng(20261224)
    env = ShepherdEnv(action=mode, max_steps=25, perception_noise=0.3)
    env.reset(seed=0)
    taken = refused = 0
    for _ in range(250):
        action, inside = _fuzz_candidate(rng, SIZE[mode])
        before = world_state(env)
        try:
            obs, reward, terminated, truncated, _ = env.step(action)
        except (TypeError, ValueError) as exc:
            assert not inside, f"{action!r} refused: {exc}"
            assert str(exc).startswith("action: ") and "\n" not in str(exc)
            assert world_state(env) == before
            refused += 1
            continue
        assert inside, f"{action!r} accepted"
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        taken += 1
        if terminated or truncated:
            env.reset()
    assert taken > 20 and refused > 100, (taken, refused)


# ---------------------------------------------------------------------- a learner


@pytest.mark.slow
@pytest.mark.parametrize("mode", BOX_MODES)
def test_ppo_learns_on_each_box_action_space(mode):
    from stable_baselines3 import PPO

    env = ShepherdEnv(action=mode, observation="flock", decision_interval=4, max_steps=200)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (SIZE[mode],)
    env.step(np.clip(action, -1.0, 1.0))
