"""Actor files of every action form (policies.actor, ``sb3:PATH``): select, parametric and
velocity.

Hand-made actors whose outputs are known (a bias and no weights) give the decision the
envs' mappings give that action; old files without an action are selectors; a flock
actor sees exactly what the envs show (the single env and each PettingZoo agent) and is
refused, up front and in one line, in a world of another number of dogs; files whose
entries disagree are refused in one line.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from policies import PolicyError, get_policy, policy_cost  # noqa: E402
from policies.actor import (  # noqa: E402
    ACTOR_FORMAT,
    ActorPolicy,
    box_action,
    flock_dogs,
    read_actor_file,
    save_actor,
)
from shepherd2d import ShepherdEnv, ShepherdParallelEnv  # noqa: E402
from shepherd2d.observation import (  # noqa: E402
    COLLECT,
    DRIVE,
    REST,
    furthest_sheep,
    velocity_decision,
)
from shepherd2d.scenario import debie2021  # noqa: E402
from shepherd2d.world import World  # noqa: E402

SIZE = {"select": 3, "parametric": 5, "velocity": 2}


def biased(action: str, bias: list[float], inputs: int = 19) -> list[tuple]:
    """One layer, no weights: the outputs are ``bias`` whatever the observation."""
    return [(np.zeros((SIZE[action], inputs)), np.asarray(bias, dtype=np.float64))]


def actor(action: str, bias: list[float], *, k: int = 1, inputs: int = 19) -> ActorPolicy:
    meta = {"observation": "flock", "action": action, "decision_interval": k}
    return ActorPolicy(biased(action, bias, inputs), meta)


def world(n_dogs: int = 1, seeds: tuple[int, ...] = (0, 1)) -> World:
    return World(debie2021().with_dogs(n_dogs), list(seeds))


# ---------------------------------------------------------------------- decisions by hand


def test_a_velocity_actor_walks_at_its_mean():
    decision = actor("velocity", [0.3, -0.4])(world().observe())
    assert decision.velocity.shape == (2, 1, 2)
    expected = np.float64(np.float32(0.3)), np.float64(np.float32(-0.4))  # the Box's float32
    assert decision.velocity[0, 0].tolist() == list(expected)
    assert decision.behaviour.tolist() == [[DRIVE], [DRIVE]]


def test_a_velocity_outside_the_box_is_clipped_then_scaled_to_the_disc():
    """(2, 0) is clipped to (1, 0); (0.9, 0.9), inside the square, is scaled to length 1
    by the env's mapping; (0, 0) rests."""
    seen = world().observe()
    assert actor("velocity", [2.0, 0.0])(seen).velocity[0, 0].tolist() == [1.0, 0.0]
    v = actor("velocity", [0.9, 0.9])(seen).velocity[0, 0]
    assert abs(np.hypot(*v) - 1.0) < 1e-12 and v[0] == v[1]
    assert actor("velocity", [0.0, 0.0])(seen).behaviour.tolist() == [[REST], [REST]]


def test_box_action_lies_in_the_box_the_env_checks():
    out = np.array([-7.0, -1.0000001, -0.3, 0.99999999, 1.0, 3e9, np.float32(1.0) + 1e-9])
    a = box_action(out)
    assert a.dtype == np.float64 and np.all((a >= -1.0) & (a <= 1.0))
    assert np.array_equal(a, a.astype(np.float32).astype(np.float64))  # float32 values


@pytest.mark.parametrize(
    ("scores", "code"),
    [([1, 0, 0], DRIVE), ([0, 1, 0], COLLECT), ([0, 0, 1], REST), ([0.5, 0.5, 0], DRIVE)],
)
def test_a_parametric_actor_s_behaviour_is_the_argmax_of_its_scores(scores, code):
    decision = actor("parametric", [*scores, 0.0, -1.0])(world().observe())
    assert decision.behaviour.tolist() == [[code], [code]]


def test_a_parametric_actor_s_angle_and_collect_choice_are_the_env_s():
    """Angle a: a pi/2 round the GCM; choice x: the sheep of rank floor((x + 1)/2 * 5) among
    the five perceived furthest (x = 0.1 is rank 2)."""
    seen = world().observe()
    decision = actor("parametric", [0.0, 1.0, 0.0, 0.5, 0.1])(seen)
    assert np.allclose(decision.drive_angle, np.float32(0.5) * np.pi / 2)
    order = furthest_sheep(seen)[0]
    assert decision.collect_index.tolist() == order[:, :, 2].tolist()


def test_a_box_actor_holds_its_action_for_k_steps():
    """k = 4: the velocity on step t is the one the actor chose on step t - t % 4 (its
    input, the dog's place relative to the flock, changes every step)."""
    w = np.zeros((2, 19))
    w[0, 1] = w[1, 2] = 20.0  # the dog's offset from the GCM, in the flock's frame
    meta = {"observation": "flock", "action": "velocity", "decision_interval": 4}
    policy = ActorPolicy([(w, np.zeros(2))], meta)
    here = world(seeds=(3,))
    used, fresh = [], []
    for _ in range(12):
        seen = here.observe()
        decision = policy(seen)
        used.append(decision.velocity.copy())
        fresh.append(velocity_decision(policy.choose(seen)).velocity)
        here.step(decision)
    for t in range(12):
        assert np.array_equal(used[t], fresh[t - t % 4]), t
    assert not np.array_equal(fresh[0], fresh[4])  # the choice did change


def test_a_held_collect_choice_is_a_rank_reread_every_step():
    """Held, a collect choice of 0.1 (rank 2) fetches the sheep of that rank *now* among
    the perceived furthest, as the env's hold does (the index is not held; under
    perception noise the ranking changes from step to step)."""
    policy = actor("parametric", [0.0, 1.0, 0.0, 0.0, 0.1], k=50)
    here = World(debie2021().replace(perception_noise=0.5), [3])
    fetched = set()
    for _ in range(20):
        seen = here.observe()
        decision = policy(seen)
        rank2 = int(furthest_sheep(seen)[0][0, 0, 2])
        assert decision.collect_index.tolist() == [[rank2]]
        fetched.add(rank2)
        here.step(decision)
    assert len(fetched) > 1  # the ranking changed within the hold


def test_an_old_file_without_an_action_is_a_selector(tmp_path):
    path = tmp_path / "old.pt"
    layers = [(np.zeros((3, 2)), np.array([0.0, 1.0, 0.0]))]
    save_actor(path, layers, {"observation": "paper", "decision_interval": 1})
    _, meta = read_actor_file(path)
    assert "action" not in meta
    policy = get_policy(f"sb3:{path}")
    assert policy.action == "select"
    decision = policy(world().observe())
    assert decision.behaviour.tolist() == [[COLLECT], [COLLECT]] and decision.velocity is None


@pytest.mark.parametrize("action", ["select", "parametric", "velocity"])
def test_every_action_form_round_trips_through_its_file(tmp_path, action):
    rng = np.random.default_rng(1)
    layers = [(rng.normal(size=(16, 19)), rng.normal(size=16)),
              (rng.normal(size=(SIZE[action], 16)), rng.normal(size=SIZE[action]))]  # fmt: skip
    path = tmp_path / f"{action}.pt"
    meta = {"observation": "flock", "action": action, "decision_interval": 2, "n_dogs": 1}
    save_actor(path, layers, meta)
    loaded = get_policy(f"sb3:{path}")
    stored = [(w.astype(np.float32), b.astype(np.float32)) for w, b in layers]
    direct = ActorPolicy([(w.astype(np.float64), b.astype(np.float64)) for w, b in stored], meta)
    seen = world(seeds=(5, 6, 7)).observe()
    a, b = loaded(seen), direct(seen)
    for field in ("behaviour", "collect_index", "drive_angle", "velocity"):
        x, y = getattr(a, field), getattr(b, field)
        assert (x is None and y is None) or np.array_equal(x, y), field


# ---------------------------------------------------------------------- observations, dogs


def test_a_flock_actor_sees_what_the_single_env_shows():
    env = ShepherdEnv(observation="flock", action="velocity", perception_noise=0.4)
    obs, _ = env.reset(seed=11)
    policy = actor("velocity", [0.1, 0.1])
    for _ in range(5):
        assert np.array_equal(policy.inputs(env.unwrapped.world.observe())[0, 0], obs)
        obs, *_ = env.step(np.array([0.5, -0.2], dtype=np.float32))


def test_a_two_dog_flock_actor_sees_each_agent_s_pettingzoo_row():
    env = ShepherdParallelEnv(2, observation="flock", action="velocity", perception_noise=0.4)
    obs, _ = env.reset(seed=4)
    policy = actor("velocity", [0.1, 0.1], inputs=21)
    assert policy.n_dogs == 2
    mine = policy.inputs(env.world.observe())[0]
    for j, agent in enumerate(env.possible_agents):
        assert np.array_equal(mine[j], obs[agent])


def test_flock_widths_count_dogs():
    assert [flock_dogs(n) for n in (19, 21, 23, 18, 20, 2)] == [1, 2, 3, None, None, None]


@pytest.mark.parametrize(("inputs", "dogs"), [(19, 3), (21, 3), (21, 1)])
def test_a_flock_actor_refuses_a_world_of_other_dogs(inputs, dogs):
    policy = actor("velocity", [0.0, 0.0], inputs=inputs)
    with pytest.raises(PolicyError, match=f"flock observation of .* this world has {dogs} dogs"):
        policy(world(dogs).observe())
    with pytest.raises(PolicyError, match="this world has"):  # asked before a command starts
        policy_cost(policy, 10, dogs)
    assert policy_cost(policy, 10, flock_dogs(inputs)) == (0, 0.0)


def test_the_command_line_refuses_the_wrong_dogs_up_front_in_one_line(tmp_path, capsys):
    from shepherd2d.cli import main as cli_main

    path = tmp_path / "v.pt"
    save_actor(path, biased("velocity", [0.2, 0.0]), {"observation": "flock",
               "action": "velocity", "decision_interval": 1, "n_dogs": 1})  # fmt: skip
    argv = ["episode", "--policy", f"sb3:{path}", "--dogs", "3", "--episodes", "2"]
    assert cli_main([*argv, "--max-steps", "5", "--no-progress"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "flock observation of one dog; this world has 3 dogs" in lines[0]
    assert captured.out == ""  # refused before any episode ran


# ---------------------------------------------------------------------- files that lie


def _payload(meta_changes: dict, *, outputs: int = 2, inputs: int = 19) -> dict:
    meta = {
        "architecture": [inputs, 4, outputs],
        "activation": "softsign",
        "observation": "flock",
        "action": "velocity",
        "decision_interval": 1,
        **meta_changes,
    }
    tensors = {
        "layer0.weight": torch.zeros(4, inputs),
        "layer0.bias": torch.zeros(4),
        "layer1.weight": torch.zeros(outputs, 4),
        "layer1.bias": torch.zeros(outputs),
    }
    meta = {k: v for k, v in meta.items() if v is not None}
    return {"format": ACTOR_FORMAT, "format_version": 1, "metadata": json.dumps(meta),
            "state_dict": tensors}  # fmt: skip


@pytest.mark.parametrize(
    ("changes", "shape", "message"),
    [
        ({}, {"outputs": 3}, "3 outputs, expected 2 (velocity x, velocity y of action 'velocity')"),
        ({"action": "parametric"}, {}, "2 outputs, expected 5"),
        ({"action": None}, {}, "2 outputs, expected 3 (the behaviours)"),  # no action: select
        ({"action": "teleport"}, {}, "action 'teleport', expected 'select'"),
        ({}, {"inputs": 8}, "8 inputs, but observation 'flock' of 1 dog has 19"),
        ({"n_dogs": 2}, {}, "19 inputs, but observation 'flock' of 2 dogs has 21"),
        ({"n_dogs": 0}, {}, "n_dogs 0 is not a whole number"),
        ({"observation": "rich", "n_dogs": 2}, {"inputs": 8}, "n_dogs 2, but observation 'rich'"),
        ({"observation": "sonar"}, {}, "observation 'sonar', expected 'paper', 'rich' or 'flock'"),
        ({"config": {"action": "parametric"}}, {}, "'config' names action 'parametric', but"),
        ({"action": None, "config": {"action": "velocity"}}, {"outputs": 3},
         "'config' names action 'velocity', but the file's action is 'select'"),
        ({"config": {"observation": "rich"}}, {}, "'config' names observation 'rich'"),
        ({"config": {"decision_interval": 5}}, {}, "'config' names decision_interval 5"),
        ({"n_dogs": 1, "scenario": {"n_dogs": 2}}, {}, "'scenario' has 2 dogs"),
        ({"reward": "bribes"}, {}, "metadata 'reward' is 'bribes', expected paper, shaped or"),
    ],
)  # fmt: skip
def test_a_file_whose_entries_disagree_is_refused_in_one_line(tmp_path, changes, shape, message):
    path = tmp_path / "lying.pt"
    torch.save(_payload(changes, **shape), path)
    with pytest.raises(PolicyError) as info:
        get_policy(f"sb3:{path}")
    assert message in str(info.value) and "\n" not in str(info.value)
    assert str(path) in str(info.value)


def test_an_honest_velocity_file_loads(tmp_path):
    path = tmp_path / "honest.pt"
    torch.save(_payload({"n_dogs": 1, "config": {"action": "velocity", "observation": "flock"},
                         "scenario": {"n_dogs": 1}, "reward": "potential"}), path)  # fmt: skip
    policy = get_policy(f"sb3:{path}")
    assert isinstance(policy, ActorPolicy) and policy.action == "velocity"


@pytest.mark.parametrize(
    ("changes", "shape", "words"),
    [
        ({}, {"outputs": 3}, "3 outputs, expected 2"),  # a "velocity" file with logits
        ({"config": {"action": "select"}}, {}, "'config' names action 'select'"),
    ],
)
def test_the_command_line_refuses_a_lying_file_in_one_line(tmp_path, capsys, changes, shape,
                                                            words):  # fmt: skip
    from shepherd2d.cli import main as cli_main

    path = tmp_path / "lying.pt"
    torch.save(_payload(changes, **shape), path)
    code = cli_main(["episode", "--policy", f"sb3:{path}", "--episodes", "1", "--no-progress"])
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and words in lines[0] and str(path) in lines[0]
    assert captured.out == ""
