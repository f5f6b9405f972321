"""The PettingZoo env, user policies, and the PPO example."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from support import ROOT

import shepherd2d
from shepherd2d import ShepherdEnv
from shepherd2d.cli import main as cli_main
from shepherd2d.scenario import ScenarioError


@pytest.mark.parametrize("m", [1, 3])
def test_parallel_api_test_passes(m):
    parallel_api_test(shepherd2d.parallel_env(n_dogs=m, max_steps=50), num_cycles=80)


def test_seed_test_passes_with_noise():
    parallel_seed_test(
        lambda: shepherd2d.parallel_env(n_dogs=2, max_steps=40, noise=0.5, perception_noise=0.3)
    )


def test_one_dog_is_the_single_env():
    par = shepherd2d.parallel_env(n_dogs=1, max_steps=120, noise=0.4)
    single = ShepherdEnv(max_steps=120, noise=0.4)
    a, _ = par.reset(seed=8)
    b, _ = single.reset(seed=8)
    assert np.array_equal(a["dog_0"], b)
    rng = np.random.default_rng(1)
    while par.agents:
        act = int(rng.integers(0, 3))
        o1, r1, t1, u1, i1 = par.step({"dog_0": act})
        o2, r2, t2, u2, i2 = single.step(act)
        assert np.array_equal(o1["dog_0"], o2) and r1["dog_0"] == r2
        assert (t1["dog_0"], u1["dog_0"]) == (t2, u2)
    assert i1["dog_0"]["metrics"] == i2["metrics"]


def test_team_reward_and_end():
    env = shepherd2d.parallel_env(n_dogs=3, max_steps=20)
    env.reset(seed=0)
    for _ in range(20):
        _, rewards, _, truncs, infos = env.step(dict.fromkeys(env.agents, 0))
        assert len(set(rewards.values())) == 1
    assert all(truncs.values()) and env.agents == []
    assert len(infos["dog_2"]["metrics"]["path_per_dog"]) == 3
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


@pytest.mark.parametrize(
    ("actions", "error", "message"),
    [
        ({"dog_0": 0}, ValueError, "missing"),
        ({"dog_0": 0, "dog_1": 0, "cat": 1}, ValueError, "unknown"),
        ({"dog_0": 0, "dog_1": 1.0}, TypeError, "action"),
        ({"dog_0": 0, "dog_1": 5}, ValueError, "action"),
        ([0, 1], TypeError, "dict"),
    ],
)
def test_bad_actions_change_nothing(actions, error, message):
    env = shepherd2d.parallel_env(n_dogs=2)
    env.reset(seed=0)
    before = env.world.pos.copy()
    with pytest.raises(error, match=message):
        env.step(actions)
    assert np.array_equal(env.world.pos, before) and env.world.t == 0


def test_bad_construction():
    with pytest.raises(ValueError, match="n_dogs"):
        shepherd2d.parallel_env(n_dogs=0)
    with pytest.raises(TypeError, match="n_dogs"):
        shepherd2d.parallel_env(n_dogs=True)
    with pytest.raises(ScenarioError, match="dog_start"):
        shepherd2d.parallel_env(n_dogs=2, dog_start=[(5.0, 5.0)])
    with pytest.raises(ScenarioError, match="n_sheep"):
        shepherd2d.parallel_env(n_dogs=2, n_sheep=-3)


# ------------------------------------------------------------------------------ user policies

USER = """
import numpy as np
from shepherd2d.observation import COLLECT, DRIVE, Decision


class TightDog:
    name = "tight"

    def __call__(self, obs):
        return Decision(
            behaviour=np.where(obs.d_far_gcm > obs.f_n, COLLECT, DRIVE),
            collect_index=obs.furthest,
        )


def codes(obs):
    return np.where(obs.d_far_gcm > obs.f_n, 1, 0)


def wrong(obs):
    return "drive"


def boom(obs):
    raise KeyError("x")


class NeedsArgs:
    def __init__(self, x):
        pass
"""


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "user_dogs.py").write_text(USER)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "user_dogs"
    sys.modules.pop("user_dogs", None)


def test_user_policies_run_like_the_builtin_one(user_module, capsys):
    argv = ["episode", "--episodes", "2", "--max-steps", "200", "--json", "--no-progress"]
    outs = []
    for policy in ("strombom", f"{user_module}:TightDog", f"{user_module}:codes"):
        assert cli_main([*argv, "--policy", policy]) == 0
        outs.append(capsys.readouterr().out.split('"config"')[0])
    assert outs[0] == outs[1] == outs[2]  # the same rule, written three ways


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("wrong", "behaviour: expected shape"),
        ("boom", "raised KeyError"),
        ("NeedsArgs", "constructible with no arguments"),
        ("missing", "has no 'missing'"),
    ],
)
def test_bad_user_policies_are_one_line(user_module, name, message, capsys):
    argv = ["episode", "--policy", f"{user_module}:{name}", "--max-steps", "20", "--no-progress"]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_unimportable_user_module_is_one_line(capsys):
    assert cli_main(["episode", "--policy", "no_such_module_xyz:P", "--no-progress"]) == 2
    assert "cannot import 'no_such_module_xyz'" in capsys.readouterr().err


@pytest.mark.slow
def test_ppo_example_trains_a_tiny_budget(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "ppo"
    argv = [sys.executable, str(ROOT / "examples/train_ppo.py"), "--steps", "512", "--envs", "4"]
    argv += ["--n-steps", "16", "--batch-size", "32", "--max-steps", "100", "--heldout", "2"]
    argv += ["--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr
    assert "env-steps (world steps" in done.stdout
    assert (out / "ppo-noise-0.0.pt").stat().st_size > 1000


def test_parallel_env_renders_every_dog():
    env = shepherd2d.parallel_env(n_dogs=2, render_mode="rgb_array")
    env.reset(seed=0)
    env.step({"dog_0": 0, "dog_1": 1})
    frame = env.render()
    assert frame.shape == (640, 640, 3) and frame.dtype == np.uint8
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        shepherd2d.parallel_env(n_dogs=2, render_mode="human")
