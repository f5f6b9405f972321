"""Train PPO (stable-baselines3) on the batched vector env: K episodes in one World.

    pip install -e ".[rl]"
    python examples/train_ppo.py --steps 20000 --envs 16 --out ppo_shepherd.zip

SB3 has its own ``VecEnv`` interface, so a small adapter hands it
:class:`shepherd2d.ShepherdVectorEnv` in ``SAME_STEP`` autoreset mode (SB3's convention:
the ended episode's last observation goes in ``info["terminal_observation"]``).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from shepherd2d import ShepherdVectorEnv


class SB3Adapter(VecEnv):
    """:class:`ShepherdVectorEnv` behind SB3's ``VecEnv`` methods."""

    def __init__(self, num_envs: int, seed: int = 0, **kwargs: Any) -> None:
        self.env = ShepherdVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        self._seed = seed
        self._actions = np.zeros(num_envs, dtype=np.int64)
        super().__init__(num_envs, self.env.single_observation_space, self.env.single_action_space)

    def reset(self) -> np.ndarray:
        obs, _ = self.env.reset(seed=self._seed)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            infos[i]["episode_metrics"] = info["metrics"][i]
        return obs, reward.astype(np.float32), done, infos

    # SB3's VecEnv asks for these; a single batched world has no per-env attributes to share.
    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.env, attr_name)] * self.num_envs

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any) -> list:
        return [getattr(self.env, method_name)(*args, **kw)]

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
        return [False] * self.num_envs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20_000, help="total env-steps")
    p.add_argument("--envs", type=int, default=16, help="episodes batched in the world")
    p.add_argument("--max-steps", type=int, default=2000, help="episode budget")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="save the model here (.zip)")
    args = p.parse_args(argv)
    env = SB3Adapter(args.envs, seed=args.seed, max_steps=args.max_steps)
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=256, seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.steps)
    obs = env.reset()
    action, _ = model.predict(obs, deterministic=True)
    print(f"trained {args.steps} env-steps on {args.envs} batched episodes; first actions {action}")
    if args.out:
        model.save(args.out)
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
