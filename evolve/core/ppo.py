"""PPO beside the GA: stable-baselines3's PPO on the batched vector env, top to bottom.

Read in order:

1. :class:`PPOConfig` -- every setting, each with its docstring (the command line's help).
2. :class:`SB3VecEnv` -- SB3's ``VecEnv`` over one :class:`~shepherd2d.ShepherdVectorEnv`
   (:class:`~evolve.core.shaping.PotentialShapedVectorEnv` for ``reward="potential"``):
   one batched world step serves every sub-environment; it also counts world steps and
   keeps each finished episode's success, steps and return.
3. :class:`CurveLogger` -- after every rollout, a row of the training curve (CSV).
4. :func:`make_model` -- the PPO model: an actor and a critic of ``net_arch`` softsign
   layers (softsign so the saved actor runs bit-reproducibly in numpy,
   :mod:`policies.actor`), one torch thread; over the selector's ``Discrete(3)`` a
   categorical policy, over a Box action (``action="parametric"`` / ``"velocity"``) SB3's
   diagonal Gaussian (a state-independent log standard deviation, initially 0).  SB3
   clips each sampled Box action to [-1, 1] before the env sees it (the env refuses
   anything outside; the log-probability is the unclipped sample's), and its
   deterministic action, the saved actor's, is the Gaussian's mean clipped the same way.
5. :func:`train` -- measure the env alone, learn, save the actor (tensors + JSON, never
   SB3's pickled ``.zip``), then evaluate the *saved file* on the project's held-out seeds
   beside Strombom, and write the metrics JSON.

Env-steps are world steps (one step of one episode's world); with ``decision_interval``
k the learner makes about one decision per k of them, and both counts are reported.
Every file is written atomically (:mod:`shepherd2d.fileio`).  Requires the ``rl`` extra
(stable-baselines3); torch runs one thread per process (these networks are tiny, and
threads only fight).
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from policies.actor import ACTION_SIZE, ActorPolicy, load_actor, save_actor
from policies.actor import OBSERVATION_SIZE as ACTOR_INPUTS
from policies.heuristics import StrombomPolicy
from shepherd2d.fileio import write_text_atomic
from shepherd2d.params import NOISE_MODELS, Range
from shepherd2d.runner import run_episodes
from shepherd2d.scenario import (
    MAX_BATCH_BYTES,
    MAX_EPISODES,
    Scenario,
    batch_problem,
    body_steps,
    debie2021,
    work_problem,
)
from shepherd2d.scenario.fields import MAX_STEPS

from .config import BudgetError, ConfigError, bounded, check_ranges
from .problem import heldout_seeds

# ---------------------------------------------------------------------- 1. settings

OBSERVATION_SIZE = dict(ACTOR_INPUTS)
"""Features per observation of one dog (:mod:`policies.actor`'s sizes: 2, 8, 19)."""
ROLLOUT_BYTES = 4
"""SB3 keeps a rollout in float32."""
ROLLOUT_FIELDS = 8
"""Per decision besides the observation: action (one entry; a Box action adds its other
entries), reward, start flag, value, log-probability, advantage, return, and the next
observation's share (rounded up)."""

REWARDS = ("paper", "shaped", "potential")
OBSERVATIONS = ("paper", "rich", "flock")
ACTIONS = ("select", "parametric", "velocity")
BOX_ACTIONS = ("parametric", "velocity")
"""The action forms SB3 learns with its Gaussian policy (the others: categorical)."""
CURVE_COLUMNS = (
    "env_steps",
    "decisions",
    "episodes",
    "success_rate",
    "median_steps",
    "mean_return",
    "seconds",
)
"""The training curve's columns: world steps and decisions so far, episodes finished so
far, and over the episodes finished since the previous row their success rate, median
steps (failures at the budget) and mean return (of the reward trained on), then seconds."""


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """One PPO training run."""

    noise: float = bounded(0.0, Range(0.0, 1.0))
    """actuation noise level (the study's noise)."""
    noise_model: str = field(default="displacement", metadata={"choices": NOISE_MODELS})
    """reading of the paper's noise equations (docs/MODEL.md; the ladder uses displacement
    and heading)."""
    steps: int = bounded(2_000_000, Range(1, 10**10))
    """env-steps (world steps, summed over the batched episodes) to train for."""
    seed: int = bounded(0, Range(0, 2**31 - 1))
    """seed of PPO and of the training episodes (sub-env i draws from seed + i)."""
    envs: int = bounded(64, Range(1, MAX_EPISODES))
    """episodes batched in the one world."""
    max_steps: int = bounded(2000, Range(1, MAX_STEPS))
    """episode budget (world steps)."""
    reward: str = field(default="shaped", metadata={"choices": REWARDS})
    """reward trained on: paper (GCM progress over the diagonal - 1/max_steps per world
    step, +1 on success), shaped (paper + Phi(s') - Phi(s) per decision: the env's,
    potential-based for discount 1, docs/envs.md) or potential (paper + gamma Phi(s') -
    Phi(s), gamma = --gamma: Ng et al.'s form, the same optimal policies under PPO's
    discount); both with Phi = -10 (route(GCM) + straggler beyond f_N) / diagonal of the
    true state, 0 at success."""
    observation: str = field(default="rich", metadata={"choices": OBSERVATIONS})
    """env observation: paper (2 features), rich (8) or flock (19: the flock in its frame,
    the five furthest sheep, the paddock's axes; docs/envs.md)."""
    action: str = field(default="select", metadata={"choices": ACTIONS})
    """action learned: select (Discrete(3): drive, collect, rest), or with SB3's Gaussian
    policy parametric (Box(5): behaviour scores, drive angle, collect choice) or velocity
    (Box(2): the dog's velocity, direct control); a Box sample is clipped to [-1, 1],
    the saved actor acts with its clipped mean; parametric and velocity need --observation
    flock."""
    decision_interval: int = bounded(10, Range(1, 10_000))
    """world steps each chosen behaviour is held for."""
    n_steps: int = bounded(64, Range(1, 100_000))
    """decisions per sub-env per rollout (SB3's n_steps)."""
    batch_size: int = bounded(512, Range(2, 10**7))
    """minibatch size of the PPO update."""
    n_epochs: int = bounded(4, Range(1, 100))
    """passes over each rollout."""
    learning_rate: float = bounded(3e-4, Range(0.0, 1.0, low_open=True))
    """Adam step size."""
    gamma: float = bounded(0.99, Range(0.0, 1.0))
    """discount per decision."""
    gae_lambda: float = bounded(0.95, Range(0.0, 1.0))
    """GAE lambda."""
    ent_coef: float = bounded(0.01, Range(0.0, 1.0))
    """entropy bonus weight."""
    width: int = bounded(64, Range(1, 1024))
    """units in each of the two hidden layers (actor and critic alike)."""
    heldout: int = bounded(100, Range(0, MAX_EPISODES))
    """held-out episodes evaluated at the end (the project's held-out seeds, from 10**9)."""

    def __post_init__(self) -> None:
        check_ranges(self, PPOConfig)
        for name, allowed in (
            ("reward", REWARDS),
            ("observation", OBSERVATIONS),
            ("action", ACTIONS),
            ("noise_model", NOISE_MODELS),
        ):
            if getattr(self, name) not in allowed:
                raise ConfigError(name, f"expected one of {', '.join(allowed)}")
        if self.action in BOX_ACTIONS and self.observation != "flock":
            raise ConfigError(
                "action",
                f"{self.action} needs the flock observation (--observation flock): the "
                f"{self.observation} observation shows neither the paddock's axes a velocity "
                "is given in nor the sheep a collect choice ranks",
            )
        if self.batch_size > self.n_steps * self.envs:
            raise ConfigError(
                "batch_size",
                f"{self.batch_size} is more than a rollout's {self.n_steps * self.envs} "
                "decisions (n_steps x envs)",
            )
        self.check_costs()

    def check_costs(self) -> None:
        """:class:`BudgetError` naming the settings whose product is too large, before
        anything is built: the one world of ``envs`` episodes and the held-out batch
        (:func:`shepherd2d.scenario.batch_problem`), the rollout buffer of ``n_steps x
        envs`` decisions (:data:`ROLLOUT_BYTES` per decision, at most
        :data:`shepherd2d.scenario.MAX_BATCH_BYTES`) and the whole work (training steps and
        the held-out episodes, in body-steps, :func:`shepherd2d.scenario.work_problem`)."""
        sc = debie2021()
        for count, name in ((self.envs, "envs"), (self.heldout, "heldout")):
            problem = batch_problem(count, sc.n_sheep, sc.n_dogs)
            if problem is not None:
                raise BudgetError((name,), problem)
        entries = OBSERVATION_SIZE[self.observation] + ROLLOUT_FIELDS
        if self.action in BOX_ACTIONS:
            entries += ACTION_SIZE[self.action] - 1
        per = ROLLOUT_BYTES * entries
        need = self.n_steps * self.envs * per
        if need > MAX_BATCH_BYTES:
            raise BudgetError(
                ("n_steps", "envs"),
                f"a rollout of {self.n_steps * self.envs} decisions needs about "
                f"{need / 1e9:.3g} GB, more than the {MAX_BATCH_BYTES / 1e9:.3g} GB it may use",
            )
        bodies = sc.n_sheep + sc.n_dogs
        work = self.steps * bodies + body_steps(2 * self.heldout, self.max_steps, sc.n_sheep, 1)
        problem = work_problem(work)
        if problem is not None:
            raise BudgetError(("steps", "heldout", "max_steps"), problem)

    def env_kwargs(self) -> dict[str, Any]:
        """The vector env's keywords (``reward="potential"``: the paper's reward, to which
        :func:`vector_env`'s env adds the shaping)."""
        base = debie2021()
        return {
            "scenario": base.replace(model=replace(base.model, noise_model=self.noise_model)),
            "noise": self.noise,
            "max_steps": self.max_steps,
            "reward": "paper" if self.reward == "potential" else self.reward,
            "observation": self.observation,
            "decision_interval": self.decision_interval,
            "action": self.action,
        }

    def stem(self) -> str:
        """The output files' name: ``ppo-noise-0.5`` (+ ``.pt``, ``.json``, ``.csv``);
        ``ppo-heading-noise-0.5`` under another reading, ``ppo-velocity-noise-0.5`` for
        another action form (``ppo-velocity-heading-noise-0.5`` both)."""
        action = "" if self.action == "select" else f"{self.action}-"
        reading = "" if self.noise_model == "displacement" else f"{self.noise_model}-"
        return f"ppo-{action}{reading}noise-{self.noise}"


# ---------------------------------------------------------------------- 2. the env adapter


def _sb3() -> Any:
    """stable-baselines3, or a one-line error naming the extra that brings it."""
    try:
        import stable_baselines3
    except ImportError:
        raise ConfigError("ppo", 'needs stable-baselines3: pip install -e ".[rl]"') from None
    return stable_baselines3


def vector_env(config: PPOConfig, num_envs: int, autoreset_mode: Any) -> Any:
    """The Gymnasium vector env of ``config``'s options: a
    :class:`~shepherd2d.ShepherdVectorEnv`, or for ``reward="potential"`` a
    :class:`~evolve.core.shaping.PotentialShapedVectorEnv` discounting by ``gamma``."""
    if config.reward == "potential":
        from .shaping import PotentialShapedVectorEnv

        return PotentialShapedVectorEnv(
            num_envs, autoreset_mode=autoreset_mode, gamma=config.gamma, **config.env_kwargs()
        )
    from shepherd2d import ShepherdVectorEnv

    return ShepherdVectorEnv(num_envs, autoreset_mode=autoreset_mode, **config.env_kwargs())


def make_vec_env(config: PPOConfig) -> Any:
    """:class:`SB3VecEnv` for ``config`` (a class made here: SB3 is imported lazily)."""
    from gymnasium.vector import AutoresetMode
    from stable_baselines3.common.vec_env import VecEnv

    class SB3VecEnv(VecEnv):
        """:class:`ShepherdVectorEnv` in ``SAME_STEP`` autoreset mode behind SB3's
        ``VecEnv`` (SB3's convention: an ended episode's last observation in
        ``info["terminal_observation"]``, time-limit ends marked so the critic
        bootstraps them).  Counts the world steps taken and records each finished
        episode as ``(success, steps, return)`` in :attr:`finished`.  Actions reach the
        env as SB3 gives them: ``(K,)`` int64 codes, or ``(K, n)`` float32 Box actions
        that SB3 has clipped to [-1, 1]."""

        def __init__(self) -> None:
            self.env = vector_env(config, config.envs, AutoresetMode.SAME_STEP)
            k = config.envs
            self._box = config.action in BOX_ACTIONS
            self._shape = (k, ACTION_SIZE[config.action]) if self._box else (k,)
            self._actions = np.zeros(self._shape, dtype=np.float32 if self._box else np.int64)
            self._steps = np.zeros(k, dtype=np.int64)  # world steps of the running episodes
            self._returns = np.zeros(k)
            self.world_steps = 0
            self.finished: list[tuple[bool, int, float]] = []
            super().__init__(k, self.env.single_observation_space, self.env.single_action_space)

        def reset(self) -> np.ndarray:
            obs, _ = self.env.reset(seed=config.seed)
            self._steps[:] = 0
            self._returns[:] = 0.0
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            kind = np.float32 if self._box else np.int64
            self._actions = np.asarray(actions, dtype=kind).reshape(self._shape)

        def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
            obs, reward, terminated, truncated, info = self.env.step(self._actions)
            done = terminated | truncated
            steps = info["steps"]  # the ended episodes' final counts (copied before restart)
            self.world_steps += int((steps - self._steps).sum())
            self._returns += reward
            infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                self.finished.append((bool(terminated[i]), int(steps[i]), float(self._returns[i])))
            self._steps = np.where(done, 0, steps)
            self._returns[done] = 0.0
            return obs, reward.astype(np.float32), done, infos

        def close(self) -> None:
            self.env.close()

        # SB3's VecEnv asks for these; one batched world has no per-env attributes.
        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            return [getattr(self.env, attr_name)] * self.num_envs

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            setattr(self.env, attr_name, value)

        def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any) -> list:
            return [getattr(self.env, method_name)(*args, **kw)]

        def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
            return [False] * self.num_envs

    return SB3VecEnv()


# ---------------------------------------------------------------------- 3. the curve


def curve_row(env: Any, decisions: int, seconds: float, since: int) -> dict[str, float | int | str]:
    """A row of :data:`CURVE_COLUMNS` over ``env.finished[since:]``."""
    recent = env.finished[since:]
    row: dict[str, float | int | str] = {
        "env_steps": env.world_steps,
        "decisions": decisions,
        "episodes": len(env.finished),
        "success_rate": "",
        "median_steps": "",
        "mean_return": "",
        "seconds": round(seconds, 3),
    }
    if recent:
        row["success_rate"] = sum(s for s, _, _ in recent) / len(recent)
        row["median_steps"] = statistics.median(t for _, t, _ in recent)
        row["mean_return"] = math.fsum(r for _, _, r in recent) / len(recent)
    return row


def curve_text(rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(CURVE_COLUMNS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def make_curve_logger(env: Any, on_row: Callable[[dict[str, Any]], None], start: float) -> Any:
    """An SB3 callback that makes a curve row after every rollout."""
    from stable_baselines3.common.callbacks import BaseCallback

    class CurveLogger(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.since = 0

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            on_row(curve_row(env, self.num_timesteps, time.perf_counter() - start, self.since))
            self.since = len(env.finished)

    return CurveLogger()


# ---------------------------------------------------------------------- 4. the model


def make_model(config: PPOConfig, env: Any) -> Any:
    """SB3's PPO with a softsign actor and critic of two ``width`` layers each."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    policy_kwargs = {
        "net_arch": {"pi": [config.width] * 2, "vf": [config.width] * 2},
        "activation_fn": torch.nn.Softsign,
    }
    from stable_baselines3.common.logger import Logger

    model = PPO(
        "MlpPolicy",
        env,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        ent_coef=config.ent_coef,
        policy_kwargs=policy_kwargs,
        seed=config.seed,
        device="cpu",
        verbose=0,
    )
    # SB3's own logger would make a folder SB3-<date> in the temporary directory per run
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def actor_layers(model: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """The actor of an SB3 PPO model as ``(weight, bias)`` pairs: its policy MLP's
    linear layers, then the action head."""
    import torch

    linears = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(model.policy.action_net)
    return [
        (m.weight.detach().cpu().numpy().copy(), m.bias.detach().cpu().numpy().copy())
        for m in linears
    ]


def sb3_actions(model: Any, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The SB3 model's deterministic actions and its action head's outputs (a selector's
    logits, a Box policy's Gaussian means, before clipping) on ``(B, F)`` observations."""
    import torch

    with torch.no_grad():
        x = torch.as_tensor(np.asarray(observations, dtype=np.float32))
        latent = model.policy.mlp_extractor.forward_actor(model.policy.extract_features(x))
        logits = model.policy.action_net(latent).numpy()
    action, _ = model.predict(observations, deterministic=True)
    return np.asarray(action), logits


# ---------------------------------------------------------------------- 5. train, evaluate


def env_rate(config: PPOConfig, world_steps: int = 200_000) -> float:
    """World steps per second of the vector env alone (the config's options), over about
    ``world_steps`` world steps: the selector always collects; a Box action is drawn
    uniformly from the box every env step (64 batches drawn before the clock starts, from
    ``config.seed``), a stand-in for an untrained Gaussian's clipped samples."""
    env = make_vec_env(config)
    env.reset()
    if config.action in BOX_ACTIONS:
        rng = np.random.default_rng(config.seed)
        size = (64, config.envs, ACTION_SIZE[config.action])
        pool = list(rng.uniform(-1.0, 1.0, size=size).astype(np.float32))
    else:
        pool = [np.ones(config.envs, dtype=np.int64)]
    start = time.perf_counter()
    turn = 0
    while env.world_steps < world_steps:
        env.step_async(pool[turn % len(pool)])
        env.step_wait()
        turn += 1
    rate = env.world_steps / (time.perf_counter() - start)
    env.close()
    return rate


def summary(steps: list[int], successes: list[bool]) -> dict[str, float | int]:
    """Success rate and median / mean steps (failures at the budget) of some episodes."""
    if not steps:
        return {"episodes": 0}
    return {
        "episodes": len(steps),
        "success": sum(successes) / len(steps),
        "median_steps": float(statistics.median(steps)),
        "mean_steps": math.fsum(steps) / len(steps),
    }


def evaluate(policy: Any, scenario: Scenario, count: int) -> dict[str, float | int]:
    """The policy on the first ``count`` held-out seeds (:func:`heldout_seeds`)."""
    metrics, _ = run_episodes(scenario, policy, heldout_seeds(count))
    return summary([m.steps for m in metrics], [m.success for m in metrics])


def train(
    config: PPOConfig,
    out: Path | None,
    *,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    bench: bool = False,
) -> dict[str, Any]:
    """Train, save and evaluate; the metrics (also written to ``OUT/<stem>.json``).

    ``out=None`` writes nothing.  ``bench``: measure the env alone first (the same
    options and batch), then train, and skip the held-out evaluation."""
    _sb3()
    import torch

    torch.set_num_threads(1)
    report: dict[str, Any] = {"config": asdict(config), "env_steps_are": "world steps"}
    if bench:
        report["env_only_steps_per_s"] = env_rate(config)
    env = make_vec_env(config)
    model = make_model(config, env)
    rows: list[dict[str, Any]] = []
    stem = config.stem()

    def row_done(row: dict[str, Any]) -> None:
        rows.append(row)
        if out is not None:
            write_text_atomic(out / f"{stem}.csv", curve_text(rows))
        if on_row is not None:
            on_row(row)

    start = time.perf_counter()
    decisions = max(1, -(-config.steps // config.decision_interval))
    logger = make_curve_logger(env, row_done, start)
    model.learn(total_timesteps=decisions, callback=logger)
    seconds = time.perf_counter() - start
    report["training"] = {
        "seconds": seconds,
        "env_steps": env.world_steps,
        "decisions": int(model.num_timesteps),
        "episodes": len(env.finished),
        "env_steps_per_s": env.world_steps / seconds,
        "decisions_per_s": model.num_timesteps / seconds,
    }
    scenario = env.env.scenario
    env.close()
    metadata = {
        "trainer": "stable-baselines3 PPO (evolve.ppo)",
        "observation": config.observation,
        "action": config.action,
        "n_dogs": scenario.n_dogs,
        "reward": config.reward,
        "decision_interval": config.decision_interval,
        "noise": {"actuation": config.noise, "perception": scenario.perception_noise},
        "env_steps": report["training"]["env_steps"],
        "decisions": report["training"]["decisions"],
        "config": asdict(config),
        "scenario": scenario.to_dict(),
    }
    if out is not None:
        save_actor(out / f"{stem}.pt", actor_layers(model), metadata)
    if not bench and config.heldout > 0:
        policy = (
            load_actor(str((out / f"{stem}.pt").resolve()))
            if out is not None
            else ActorPolicy(actor_layers_f64(model), metadata)
        )
        report["heldout"] = {
            "seeds": f"heldout_seeds({config.heldout}): {heldout_seeds(1)[0]} onwards",
            "ppo": evaluate(policy, scenario, config.heldout),
            "strombom": evaluate(StrombomPolicy(), scenario, config.heldout),
        }
    if out is not None:
        report["files"] = {k: f"{stem}.{k}" for k in ("pt", "csv", "json")}
        write_text_atomic(out / f"{stem}.json", json.dumps(report, indent=1, allow_nan=False))
    return report


BASELINES = ("strombom", "collect", "drive", "rest")
"""The fixed policies :func:`baseline_returns` scores."""


def baseline_returns(config: PPOConfig, episodes: int = 20) -> list[dict[str, Any]]:
    """What the env's reward says of the fixed policies: for each of :data:`BASELINES`,
    run ``episodes`` episodes (one per sub-env of a vector env seeded ``config.seed``,
    the config's options) and report success, median steps, the mean undiscounted and
    discounted (``config.gamma`` per decision) return, the mean |reward| per decision
    and the share of the return the success bonus makes.  The numbers of docs/envs.md's
    diagnosis (``evolve-ppo --baselines``)."""
    from gymnasium.vector import AutoresetMode

    from policies import get_policy

    if config.action != "select":
        raise ConfigError("action", "the baselines are selectors: they score action select")
    rows = []
    for name in BASELINES:
        policy = get_policy(name)
        env = vector_env(config, episodes, AutoresetMode.NEXT_STEP)
        env.reset(seed=config.seed)
        assert env.world is not None
        done = np.zeros(episodes, dtype=bool)
        success = np.zeros(episodes, dtype=bool)
        total = np.zeros(episodes)
        discounted = np.zeros(episodes)
        size = np.zeros(episodes)
        decisions = np.zeros(episodes)
        discount = 1.0
        steps = np.zeros(episodes, dtype=np.int64)
        while not done.all():
            actions = policy(env.world.observe()).behaviour[:, 0].astype(np.int64)
            _, reward, terminated, truncated, info = env.step(actions)
            live = ~done
            total[live] += reward[live]
            discounted[live] += discount * reward[live]
            size[live] += np.abs(reward[live])
            decisions[live] += 1
            ended = live & (terminated | truncated)
            success[ended] = terminated[ended]
            steps[ended] = info["steps"][ended]
            done |= ended
            discount *= config.gamma
        env.close()
        rows.append(
            {
                "policy": name,
                **summary(steps.tolist(), success.tolist()),
                "mean_return": float(total.mean()),
                "mean_discounted_return": float(discounted.mean()),
                "mean_abs_reward": float((size / decisions).mean()),
                "bonus_share": float(success.sum() / max(np.abs(total).sum(), 1e-12)),
            }
        )
    return rows


def format_baselines(rows: list[dict[str, Any]], config: PPOConfig) -> str:
    head = (
        f"reward={config.reward} observation={config.observation} "
        f"decision_interval={config.decision_interval} noise={config.noise} "
        f"gamma={config.gamma}\n"
        f"{'policy':9} {'success':>7} {'median':>7} {'return':>8} {'disc.ret':>9} "
        f"{'|r|/dec':>9} {'bonus':>6}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['policy']:9} {r['success']:7.0%} {r['median_steps']:7.0f} "
            f"{r['mean_return']:8.4f} {r['mean_discounted_return']:9.5f} "
            f"{r['mean_abs_reward']:9.2e} {r['bonus_share']:6.0%}"
        )
    return "\n".join(lines)


def actor_layers_f64(model: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`actor_layers` as the loader holds them (float64 copies of the float32)."""
    return [(w.astype(np.float64), b.astype(np.float64)) for w, b in actor_layers(model)]


def format_report(report: dict[str, Any]) -> str:
    """A few lines for the terminal."""
    t = report["training"]
    lines = [
        f"trained {t['env_steps']} env-steps (world steps; {t['decisions']} decisions) in "
        f"{t['seconds']:.1f} s: {t['env_steps_per_s']:.0f} env-steps/s, "
        f"{t['decisions_per_s']:.0f} decisions/s, {t['episodes']} episodes"
    ]
    if "env_only_steps_per_s" in report:
        rate = report["env_only_steps_per_s"]
        lines.append(
            f"vector env alone: {rate:.0f} env-steps/s; training runs at "
            f"{t['env_steps_per_s'] / rate:.2f} x that"
        )
    for name, r in report.get("heldout", {}).items():
        if isinstance(r, dict):
            lines.append(
                f"held-out {name}: success {r['success']:.0%}, median steps "
                f"{r['median_steps']:.0f} ({r['episodes']} episodes)"
            )
    return "\n".join(lines)


__all__ = [
    "CURVE_COLUMNS",
    "PPOConfig",
    "actor_layers",
    "env_rate",
    "evaluate",
    "format_report",
    "make_model",
    "make_vec_env",
    "sb3_actions",
    "train",
    "vector_env",
]
