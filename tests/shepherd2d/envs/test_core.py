"""The three environments side by side: the same errors for the same mistakes.

The single, vector and PettingZoo envs share one core (:mod:`shepherd2d.envs.core`), so
stepping with no episode running, a bad action, an unknown keyword and a bad keyword
value are refused alike, each message naming the class that refused it.
"""

from __future__ import annotations

import inspect
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from gymnasium.error import ResetNeeded

from shepherd2d import ScenarioError, ShepherdEnv, ShepherdParallelEnv, ShepherdVectorEnv
from shepherd2d.envs.core import ResetNeededError

K = 2
"""Sub-environments of the vector env, dogs of the parallel env."""


@dataclass(frozen=True)
class Kind:
    """How to build one of the envs and how to write an action for it."""

    cls: type
    make: Callable[..., Any]
    act: Callable[[Any, Any], Any]
    """``act(env, value)``: the env's step argument with every dog doing ``value``."""

    def __repr__(self) -> str:
        return self.cls.__name__


def _agents(env: Any, value: Any) -> dict[str, Any]:
    return dict.fromkeys(env.possible_agents, value)


KINDS = [
    Kind(ShepherdEnv, lambda **kw: ShepherdEnv(**kw), lambda env, v: v),
    Kind(
        ShepherdVectorEnv,
        lambda **kw: ShepherdVectorEnv(K, **kw),
        lambda env, v: np.full(K, v),
    ),
    Kind(ShepherdParallelEnv, lambda **kw: ShepherdParallelEnv(K, **kw), _agents),
]


@pytest.mark.parametrize("kind", KINDS, ids=repr)
def test_step_before_reset_needs_a_reset(kind):
    env = kind.make()
    with pytest.raises(ResetNeededError, match=r"call reset\(\)") as info:
        env.step(kind.act(env, 0))
    assert isinstance(info.value, ResetNeeded) and isinstance(info.value, RuntimeError)


@pytest.mark.parametrize("kind", [k for k in KINDS if k.cls is not ShepherdVectorEnv], ids=repr)
def test_step_after_the_episode_ended_needs_a_reset(kind):
    env = kind.make(max_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        env.step(kind.act(env, 2))
    with pytest.raises(ResetNeededError, match="ended"):
        env.step(kind.act(env, 2))
    env.reset(seed=0)
    env.step(kind.act(env, 2))  # a reset makes it usable again


def test_the_vector_env_restarts_ended_episodes_itself_and_refuses_after_close():
    env = ShepherdVectorEnv(K, max_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        *_, truncated, _ = env.step(np.full(K, 2))
    assert truncated.all()
    env.step(np.full(K, 2))  # autoreset: the next episodes begin
    env.close()
    with pytest.raises(ResetNeededError):
        env.step(np.full(K, 2))


@pytest.mark.parametrize("kind", KINDS, ids=repr)
@pytest.mark.parametrize(
    ("value", "error"),
    [(1.5, TypeError), (1.0, TypeError), (True, TypeError), (3, ValueError), (-1, ValueError)],
    ids=repr,
)
def test_bad_actions_are_refused_alike_and_change_nothing(kind, value, error):
    env = kind.make()
    env.reset(seed=1)
    before = env.world.pos.copy()
    with pytest.raises(error, match=r"^actions?\b"):
        env.step(kind.act(env, value))
    assert np.array_equal(env.world.pos, before) and env.world.t == 0
    env.step(kind.act(env, 0))  # and the env goes on


def _listed(message: str) -> list[str]:
    return message.split("accepted: ", 1)[1].split(", ")


@pytest.mark.parametrize("kind", KINDS, ids=repr)
def test_an_unknown_keyword_lists_only_accepted_ones(kind):
    name = kind.cls.__name__
    with pytest.raises(TypeError, match=rf"^{name}: unexpected keyword argument\(s\) n_shep;"):
        kind.make(n_shep=30)
    with pytest.raises(TypeError) as info:
        kind.make(n_shep=30)
    listed = _listed(str(info.value))
    assert "n_sheep" in listed and "name" not in listed
    assert len(listed) == len(set(listed))
    # Every listed keyword is taken: its default (None for a scenario keyword) is accepted.
    defaults = {
        p.name: p.default
        for p in inspect.signature(kind.cls).parameters.values()
        if p.default is not inspect.Parameter.empty
    }
    for keyword in listed:
        kind.cls(**{keyword: defaults.get(keyword)})


def test_the_parallel_env_renders_at_the_size_it_lists():
    env = ShepherdParallelEnv(K, render_mode="rgb_array", render_size=(96, 64))
    env.reset(seed=0)
    assert env.render().shape == (64, 96, 3)
    env.close()
    with pytest.raises(ValueError, match="size"):
        ShepherdParallelEnv(K, render_mode="rgb_array", render_size=(100, 64))


def test_the_vector_env_does_not_render():
    with pytest.raises(TypeError, match="ShepherdVectorEnv: no render_mode"):
        ShepherdVectorEnv(K, render_mode="rgb_array")
    with pytest.raises(TypeError, match="render_size; accepted") as info:
        ShepherdVectorEnv(K, render_size=(64, 64))
    assert not any(k.startswith("render") for k in _listed(str(info.value)))


@pytest.mark.parametrize("kind", KINDS, ids=repr)
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_sheep": 0}, "n_sheep"),
        ({"n_sheep": 2.5}, "n_sheep"),
        ({"goal": "corner"}, "goal"),
        ({"goal": (0.0, float("nan"))}, "goal[1]"),
        ({"obstacles": ["rock"]}, "obstacles[0]"),
        ({"noise": 1.5}, "actuation_noise"),
        ({"dog_start": "x"}, "dog_start"),
    ],
    ids=repr,
)
def test_a_bad_keyword_value_is_a_scenario_error_naming_class_and_keyword(kind, kwargs, field):
    with pytest.raises(ScenarioError) as info:
        kind.make(**kwargs)
    assert info.value.source == kind.cls.__name__, str(info.value)
    assert info.value.field == field, str(info.value)
    assert re.match(rf"^{kind.cls.__name__}: {re.escape(field)}: ", str(info.value))


@pytest.mark.parametrize("kind", KINDS, ids=repr)
def test_none_keeps_the_scenario_value_and_noise_is_actuation_noise(kind):
    env = kind.make(n_sheep=None, noise=0.25, max_steps=77)
    sc = env.scenario
    assert (sc.n_sheep, sc.actuation_noise, sc.max_steps) == (20, 0.25, 77)
    with pytest.raises(TypeError, match=rf"^{kind.cls.__name__}: give noise or actuation_noise"):
        kind.make(noise=0.1, actuation_noise=0.2)
