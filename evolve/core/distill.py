"""The learned dog by imitation of the lookahead oracle: behaviour cloning, then DAgger.

Read in order:

1. :class:`DistillConfig` -- every setting, each with its docstring (the command's help).
2. The *problem*, pure tasks a backend runs anywhere (:func:`rollout`): a batch of episodes
   is driven either by the oracle (its own choice, held for its ``every`` steps) or by the
   learner, and at every ``label_every``-th step each running episode's state is labelled
   with the oracle's view of that very state (:meth:`policies.LookaheadPolicy.
   branch_scores`, as an estimated cost-to-go of each behaviour, :func:`branch_costs`):
   the state as the learner sees it (:func:`shepherd2d.observation.flock_features`,
   perception noise applied), the costs as the oracle finds them with the true state.
3. The *learner* (:func:`fit`): an MLP of softsign layers over the flock features, trained
   from scratch each round on every labelled state so far, by cross-entropy against soft
   targets (:func:`targets_of`: a state whose branches cost about the same teaches "any",
   one with a clear winner teaches that one), Adam, one torch thread, seeded; its
   parameters handed on as :class:`policies.learned.LearnedPolicy` (whose compiled forward
   is what the next rollouts and every evaluation run).
4. :func:`distill`, the loop (Ross, Gordon and Bagnell 2011): round 0 clones the oracle's
   own episodes; round r >= 1 lets the oracle drive a fraction ``mixture ** r`` of the
   episodes and the last network the rest, labels what they visit, adds it and trains
   again; after each round the network is measured on validation seeds (success,
   median steps with failures counted at the budget, efficiency: the kinematic bound over
   the steps taken), and the best round on validation is the result.

Every task is a pure function of its inputs (scenario, seeds, network), each episode's
labels are its own (the oracle's branches of an episode do not depend on the other
episodes in its batch, and the network's forward is per row), and training runs in the
driver: the same settings give the same bytes whatever the worker count.  Resuming after
a stop continues from the rounds written (:class:`RoundStore`) and gives the bytes of the
run that never stopped.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from policies.learned import LearnedPolicy, n_params
from policies.lookahead import LookaheadPolicy, costs_of, parse_lookahead
from shepherd2d.fileio import write_bytes_atomic, write_text_atomic
from shepherd2d.observation import DRIVE, Decision, flock_features
from shepherd2d.scenario import Scenario, batch_problem

from .config import ConfigError
from .problem import VALIDATION_BASE

# ---------------------------------------------------------------------- 1. settings

TRAIN_BASE = 600_000_000
"""First training seed of a distillation (training seeds lie below 10**9, as every run's):
round r of seed s draws ``TRAIN_BASE + s * 10**6 + r * 10**4 + i``."""
VALIDATION_OFFSET = 300_000_000
"""Validation seeds of a distillation: ``VALIDATION_BASE + VALIDATION_OFFSET + i``, apart
from the GA's validation seeds and from every held-out seed."""
MAX_LABELS = 5_000_000
"""Most labelled states a run may gather (their features are kept in memory)."""


@dataclass(frozen=True)
class DistillConfig:
    """Every setting of a distillation; the defaults are the shipped dogs'."""

    teacher: str = "lookahead:horizon=300,every=20"
    """The oracle whose choices are imitated (``lookahead[:horizon=H,every=E]``)."""
    rounds: int = 0
    """DAgger rounds after the first (round 0 clones the oracle's own episodes)."""
    episodes: int = 64
    """Training episodes per round."""
    label_every: int = 10
    """Steps between two labelled states of a learner-driven episode (the oracle-driven
    ones are labelled where the oracle decides)."""
    mixture: float = 0.5
    """Round r lets the oracle drive ``round(episodes * mixture ** r)`` of its episodes."""
    temperature: float = 20.0
    """How many steps of the oracle's estimated cost-to-go make its preference sharp: a
    labelled state's target is ``softmax(-(cost - best) / temperature)`` over the three
    behaviours (:func:`branch_costs`), so a state whose branches cost about the same
    teaches "any", and one with a clear winner teaches that one."""
    hidden: tuple[int, ...] = (16,)
    """Widths of the hidden layers."""
    epochs: int = 60
    """Passes over all the labels in each round's training."""
    batch_size: int = 256
    learning_rate: float = 3e-3
    weight_decay: float = 1e-5
    validation_episodes: int = 60
    """Episodes each round's network is measured on (validation seeds), to pick the round."""
    finetune_generations: int = 40
    """Generations of CMA-ES after the imitation, on the episodes' own outcome (0: none);
    40 keeps a dog's training within 30 minutes on 2 cores."""
    finetune_population: int = 20
    """Networks per fine-tuning generation."""
    finetune_episodes: int = 24
    """Episodes per network per generation (the same seeds for the whole generation)."""
    finetune_sigma: float = 0.05
    """CMA-ES's initial step size, round the imitated network's weights."""
    validate_every: int = 5
    """Generations between two validations of CMA-ES's mean network."""
    seed: int = 0
    workers: int = 1
    """Processes the rollouts run in (the results do not depend on it)."""

    def checked(self) -> DistillConfig:
        """This config, or a :class:`ConfigError` naming the first setting out of range."""

        def whole(name: str, lo: int, hi: int) -> None:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ConfigError(name, f"must be a whole number in [{lo}, {hi}], got {value!r}")

        whole("rounds", 0, 100)
        whole("episodes", 1, 10_000)
        whole("label_every", 1, 10_000)
        whole("epochs", 1, 10_000)
        whole("batch_size", 1, 1_000_000)
        whole("validation_episodes", 1, 10_000)
        whole("finetune_generations", 0, 10_000)
        whole("finetune_population", 2, 1000)
        whole("finetune_episodes", 1, 10_000)
        whole("validate_every", 1, 10_000)
        whole("seed", 0, 999)
        whole("workers", 1, 64)
        for name, lo, hi in (
            ("mixture", 0.0, 1.0),
            ("temperature", 0.1, 10_000.0),
            ("finetune_sigma", 1e-6, 10.0),
            ("learning_rate", 1e-8, 1.0),
            ("weight_decay", 0.0, 1.0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(name, f"must be a number, got {value!r}")
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ConfigError(name, f"must lie in [{lo:g}, {hi:g}], got {value!r}")
        if not self.hidden or len(self.hidden) > 8:
            raise ConfigError("hidden", "give 1 to 8 hidden layer widths")
        if any(
            isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= 1024 for w in self.hidden
        ):
            raise ConfigError(
                "hidden", f"every width must lie in [1, 1024], got {list(self.hidden)}"
            )
        try:
            parse_lookahead(self.teacher)
        except Exception as exc:
            raise ConfigError("teacher", str(exc)) from None
        return self


def train_seeds(config: DistillConfig, round_: int) -> list[int]:
    base = TRAIN_BASE + config.seed * 10**6 + round_ * 10**4
    return [base + i for i in range(config.episodes)]


def validation_seeds(config: DistillConfig) -> list[int]:
    return [VALIDATION_BASE + VALIDATION_OFFSET + i for i in range(config.validation_episodes)]


def oracle_driven(config: DistillConfig, round_: int) -> int:
    """How many of round ``round_``'s episodes the oracle drives (all of round 0's)."""
    return config.episodes if round_ == 0 else round(config.episodes * config.mixture**round_)


def check_cost(config: DistillConfig, scenario: Scenario) -> None:
    """A :class:`ConfigError` when a rollout batch or the oracle's scratch world would be
    larger than a batch may be, or the labels more than :data:`MAX_LABELS` -- before any
    work starts."""
    teacher = parse_lookahead(config.teacher)
    chunk = math.ceil(config.episodes / config.workers)
    scratch, _ = teacher.cost(chunk, scenario.n_dogs)
    for what, episodes in (("episodes", chunk), ("teacher", scratch)):
        problem = batch_problem(episodes, scenario.n_sheep, scenario.n_dogs)
        if problem is not None:
            raise ConfigError(what, problem)
    per_round = (
        config.episodes
        * scenario.n_dogs
        * math.ceil(scenario.max_steps / min(config.label_every, teacher.every))
    )
    if per_round * (config.rounds + 1) > MAX_LABELS:
        raise ConfigError(
            "rounds",
            f"up to {per_round * (config.rounds + 1)} labelled states, more than the "
            f"{MAX_LABELS} a run may keep",
        )


# ---------------------------------------------------------------------- 2. the problem


@dataclass(frozen=True)
class RolloutTask:
    """Episodes to drive and label: by the oracle (``params`` None) or by the network."""

    scenario: Scenario
    seeds: tuple[int, ...]
    teacher: str
    label_every: int
    params: np.ndarray | None = None
    widths: tuple[int, ...] = ()
    label: bool = True
    """False: only drive (an evaluation) -- no oracle is consulted."""
    learner_continues: bool = True
    """Label a network-driven state with the oracle's branches continued by that network
    (instead of Strombom's rule): what is best now given how the network goes on."""


@dataclass
class Labelled:
    """What a rollout returns: the labelled states (features, the oracle's estimated
    cost-to-go of each behaviour, :func:`branch_costs`) and the episodes' outcome
    (success, steps, kinematic bound), in seed order."""

    features: np.ndarray
    costs: np.ndarray
    success: np.ndarray
    steps: np.ndarray
    bounds: np.ndarray


branch_costs = costs_of
"""The oracle's branch scores as estimated costs-to-go (:func:`policies.lookahead.costs_of`)."""


def targets_of(costs: np.ndarray, temperature: float) -> np.ndarray:
    """Soft targets ``softmax(-(cost - best) / temperature)`` over the last axis."""
    gap = costs - costs.min(axis=-1, keepdims=True)
    weights = np.exp(-gap / temperature)
    return weights / weights.sum(axis=-1, keepdims=True)


def rollout(task: RolloutTask) -> Labelled:
    """Drive the task's episodes to their end and label what they visit (see the module
    docstring).  A pure function of the task."""
    from shepherd2d.world import World

    world = World(task.scenario, list(task.seeds))
    learner = None if task.params is None else LearnedPolicy(task.params, task.widths)
    teacher: LookaheadPolicy | None = None
    if task.label or task.params is None:
        teacher = parse_lookahead(task.teacher)
        if learner is not None and task.learner_continues:
            teacher.continuation = LearnedPolicy(task.params, task.widths)
        teacher.bind(world)
    width = flock_width(world)
    # Per episode, so that the states come out episode by episode (in seed order) however
    # the episodes are split into tasks.
    features: list[list[np.ndarray]] = [[] for _ in task.seeds]
    costs: list[list[np.ndarray]] = [[] for _ in task.seeds]
    plan = np.full((world.n_episodes, world.n_dogs), DRIVE, dtype=np.int64)
    every = task.label_every if learner is not None else teacher.every  # type: ignore[union-attr]
    while not world.done:
        obs = world.observe()
        if task.label and obs.step % every == 0:
            assert teacher is not None
            cost = teacher.branch_costs(obs)
            seen = flock_features(obs)
            for e in np.flatnonzero(obs.active):
                features[e].append(seen[e].reshape(-1, width))
                costs[e].append(cost[e].reshape(-1, 3))
            chosen = np.argmin(np.nan_to_num(cost, nan=0.0), axis=-1)  # ties: the lower code
            plan = np.where(obs.active[:, None], chosen, plan)
        if learner is None:
            decision = Decision(behaviour=plan.copy(), collect_index=obs.furthest)
        else:
            decision = learner(obs)
        world.step(decision)
    metrics = world.metrics()
    rows = [row for episode in features for row in episode]
    labels = [row for episode in costs for row in episode]
    return Labelled(
        features=np.concatenate(rows) if rows else np.zeros((0, width)),
        costs=np.concatenate(labels) if labels else np.zeros((0, 3)),
        success=np.array([m.success for m in metrics]),
        steps=np.array([m.steps for m in metrics], dtype=np.int64),
        bounds=np.array([m.bound_steps for m in metrics], dtype=np.int64),
    )


def flock_width(world: Any) -> int:
    from shepherd2d.observation import FLOCK_SHEEP

    return 9 + 2 * FLOCK_SHEEP + 2 * (world.n_dogs - 1)


def run_tasks(
    tasks: Sequence[RolloutTask], backend: Any, on_result: Callable[[Any], None] | None = None
) -> Labelled:
    """Every task on ``backend`` (results in task order), joined into one."""
    parts = backend.map(rollout, list(tasks), on_result=on_result)
    return Labelled(
        features=np.concatenate([p.features for p in parts]),
        costs=np.concatenate([p.costs for p in parts]),
        success=np.concatenate([p.success for p in parts]),
        steps=np.concatenate([p.steps for p in parts]),
        bounds=np.concatenate([p.bounds for p in parts]),
    )


def split(seeds: Sequence[int], pieces: int) -> list[tuple[int, ...]]:
    """``seeds`` in ``pieces`` consecutive runs (fewer when there are fewer seeds)."""
    pieces = max(1, min(pieces, len(seeds)))
    size = math.ceil(len(seeds) / pieces)
    return [tuple(seeds[i : i + size]) for i in range(0, len(seeds), size)]


# ---------------------------------------------------------------------- 3. the learner


def fit(
    features: np.ndarray, costs: np.ndarray, config: DistillConfig, seed: int
) -> tuple[np.ndarray, tuple[int, ...], float]:
    """An MLP trained on the labelled states (cross-entropy against the soft targets of
    :func:`targets_of`); its flat parameters (the layout of
    :class:`policies.learned.LearnedPolicy`), widths and its agreement with the oracle
    (the share of states where its choice costs no more than one temperature above the
    best, by the oracle's estimate)."""
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    widths = (features.shape[1], *config.hidden, 3)
    layers: list[Any] = []
    for i in range(len(widths) - 1):
        layers.append(torch.nn.Linear(widths[i], widths[i + 1], dtype=torch.float64))
        if i < len(widths) - 2:
            layers.append(torch.nn.Softsign())
    net = torch.nn.Sequential(*layers)
    x = torch.from_numpy(np.ascontiguousarray(features, dtype=np.float64))
    p = torch.from_numpy(np.ascontiguousarray(targets_of(costs, config.temperature)))
    optimiser = torch.optim.Adam(
        net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    generator = torch.Generator().manual_seed(seed)
    n = x.shape[0]
    for _ in range(config.epochs if n else 0):
        order = torch.randperm(n, generator=generator)
        for start in range(0, n, config.batch_size):
            rows = order[start : start + config.batch_size]
            logp = torch.nn.functional.log_softmax(net(x[rows]), dim=1)
            loss = -(p[rows] * logp).sum(dim=1).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    agreement = 0.0
    if n:
        with torch.no_grad():
            chosen = net(x).argmax(dim=1).numpy()
        gap = costs[np.arange(n), chosen] - costs.min(axis=1)
        agreement = float((gap <= config.temperature).mean())
    parts = []
    for layer in net:
        if isinstance(layer, torch.nn.Linear):
            parts += [layer.weight.detach().numpy().reshape(-1), layer.bias.detach().numpy()]
    params = np.concatenate(parts).astype(np.float64)
    assert params.shape[0] == n_params(widths)
    return params, widths, agreement


# ---------------------------------------------------------------------- 4. the loop

CURVE_COLUMNS = (
    "round",
    "stage",
    "oracle_episodes",
    "labels",
    "agreement",
    "generation",
    "fitness_mean",
    "fitness_best",
    "validation_success",
    "validation_median_steps",
    "validation_efficiency",
)
"""The curve, a row per imitation round (stage ``imitation``: labelled states gathered so
far, how often the network's choice on them costs at most one temperature more than the
oracle's best, :func:`fit`) and per validated fine-tuning generation (stage ``finetune``:
the generation's mean and best fitness), each with its network's validation success
rate, median steps (failures at the budget) and efficiency (mean of kinematic bound /
steps taken).  A cell a stage does not have is empty."""


def outcome(result: Labelled, budget: int) -> tuple[float, float, float]:
    """Success rate, median steps (failures at ``budget``), mean efficiency (bound over
    steps, 0 for a failure) of a rollout's episodes."""
    steps = np.where(result.success, result.steps, budget)
    efficiency = np.where(result.success, result.bounds / np.maximum(result.steps, 1), 0.0)
    return (
        float(result.success.mean()),
        float(statistics.median(steps.tolist())),
        float(efficiency.mean()),
    )


class RoundStore:
    """A run's folder: one file per finished round (its new labels and its network) and
    the curve so far, each written atomically and the round's file last, so a stop at any
    moment leaves the finished rounds to resume from."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.rounds = out / "rounds"

    def path(self, round_: int) -> Path:
        return self.rounds / f"round-{round_:03d}.npz"

    def finished(self) -> list[int]:
        done = []
        while self.path(len(done)).is_file():
            done.append(len(done))
        return done

    def save(self, round_: int, arrays: dict[str, np.ndarray]) -> None:
        import io

        self.rounds.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        write_bytes_atomic(self.path(round_), buffer.getvalue())

    def load(self, round_: int) -> dict[str, np.ndarray]:
        with np.load(self.path(round_), allow_pickle=False) as data:
            return {k: data[k] for k in data.files}

    @property
    def finetune_path(self) -> Path:
        return self.out / "finetune.json"

    def save_finetune(self, state: dict[str, Any]) -> None:
        """The fine-tuning's state after a generation (the searcher's told values and the
        validation rows), replacing the last atomically."""
        write_text_atomic(self.finetune_path, json.dumps(state, allow_nan=False) + "\n")

    def load_finetune(self) -> dict[str, Any] | None:
        if not self.finetune_path.is_file():
            return None
        try:
            state = json.loads(self.finetune_path.read_text())
        except (OSError, ValueError):
            raise ConfigError("resume", f"{self.finetune_path}: not readable JSON") from None
        if not (isinstance(state, dict) and {"searcher", "rows"} <= set(state)):
            raise ConfigError("resume", f"{self.finetune_path}: not a fine-tuning state")
        return state


@dataclass
class DistillResult:
    """The run: every round's curve row, the chosen round and its network."""

    curve: list[dict[str, Any]] = field(default_factory=list)
    best_round: int = -1
    params: np.ndarray | None = None
    widths: tuple[int, ...] = ()


def best_of(curve: Sequence[dict[str, Any]]) -> int:
    """The round with the highest validation success, then the fewest median steps, then
    the earliest."""
    return min(
        range(len(curve)),
        key=lambda r: (-curve[r]["validation_success"], curve[r]["validation_median_steps"], r),
    )


def distill(
    scenario: Scenario,
    config: DistillConfig,
    store: RoundStore,
    backend: Any,
    on_round: Callable[[dict[str, Any]], None] | None = None,
    on_task: Callable[[Any], None] | None = None,
) -> DistillResult:
    """The loop of the module docstring, resuming after the rounds and generations
    ``store`` holds."""
    config.checked()
    pieces = backend.chunks_for(config.episodes)
    result = DistillResult()
    seen: list[dict[str, np.ndarray]] = []
    for round_ in range(config.rounds + 1):
        if round_ < len(store.finished()):
            saved = store.load(round_)
        else:
            saved = _round(scenario, config, round_, seen, backend, pieces, on_task)
            store.save(round_, saved)
        seen.append(saved)
        row = json.loads(str(saved["row"]))
        result.curve.append(row)
        if on_round is not None:
            on_round(row)
    result.best_round = best_of(result.curve)
    best = seen[result.best_round]
    result.params, result.widths = best["params"], tuple(int(w) for w in best["widths"])
    if config.finetune_generations:
        finetune(scenario, config, store, backend, result, on_round)
    return result


# ---------------------------------------------------------------------- 5. fine-tuning

FINETUNE_OFFSET = 900_000
"""Fine-tuning generation g of seed s draws its episodes from
``TRAIN_BASE + s * 10**6 + FINETUNE_OFFSET + g * 100``, apart from the imitation's."""


def fitness(result: Labelled, scenario: Scenario, final_distance: np.ndarray) -> float:
    """The mean over episodes of Eq. 14 with the sign its text means (:mod:`evolve.core.
    problem`): ``2 - steps / max_steps`` for a flock penned, ``1 - D / diagonal`` (the
    GCM's final distance to the goal) for one that was not, so every success outranks
    every failure."""
    done = 2.0 - result.steps / scenario.max_steps
    short = 1.0 - final_distance / scenario.diagonal
    return float(np.where(result.success, done, short).mean())


@dataclass(frozen=True)
class EvalTask:
    """Networks (rows of ``params``) each on the same episodes: their fitnesses
    (:func:`fitness`), all run in one batched world."""

    scenario: Scenario
    seeds: tuple[int, ...]
    params: np.ndarray
    widths: tuple[int, ...]


def evaluate(task: EvalTask) -> list[float]:
    """Every network of ``task`` on its episodes, to their end (a pure function: a world's
    episodes do not depend on which others share it, nor a row on the other networks)."""
    from shepherd2d.world import World

    n, e = task.params.shape[0], len(task.seeds)
    world = World(task.scenario, list(task.seeds) * n)
    index = np.repeat(np.arange(n), e)
    policy = LearnedPolicy(task.params, task.widths, index=index)
    while not world.done:
        world.step(policy(world.observe()))
    metrics = world.metrics()
    values = []
    for r in range(n):
        part = metrics[r * e : (r + 1) * e]
        result = Labelled(
            features=np.zeros((0, 0)),
            costs=np.zeros((0, 3)),
            success=np.array([m.success for m in part]),
            steps=np.array([m.steps for m in part], dtype=np.int64),
            bounds=np.array([m.bound_steps for m in part], dtype=np.int64),
        )
        values.append(fitness(result, task.scenario, np.array([m.final_gcm_goal for m in part])))
    return values


def finetune(
    scenario: Scenario,
    config: DistillConfig,
    store: RoundStore,
    backend: Any,
    result: DistillResult,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> None:
    """CMA-ES on the imitated network's weights (pycma through :class:`evolve.core.cmaes.
    CMAES`, its state replayed from the told fitness on resume, nothing pickled): each
    generation every network runs the same ``finetune_episodes`` training episodes and is
    told its :func:`fitness`; every ``validate_every`` generations CMA-ES's mean network
    runs the validation episodes, and the best network on validation (the imitated one
    included) is the result."""
    from .cmaes import CMAES
    from .config import GAConfig

    assert result.params is not None
    x0, widths = result.params, result.widths
    searcher_config = GAConfig(
        population=config.finetune_population, sigma=config.finetune_sigma, seed=config.seed
    )
    saved = store.load_finetune()
    if saved is None:
        searcher = CMAES(config=searcher_config, x0=x0)
        rows: list[dict[str, Any]] = []
    else:
        searcher = CMAES.from_state(searcher_config, x0, saved["searcher"])
        rows = saved["rows"]
    for row in rows:
        result.curve.append(row)
        if on_row is not None:
            on_row(row)
    while searcher.generation <= config.finetune_generations:
        g = searcher.generation
        base = TRAIN_BASE + config.seed * 10**6 + FINETUNE_OFFSET + g * 100
        seeds = tuple(range(base, base + config.finetune_episodes))
        asked = np.asarray(searcher.ask(), dtype=np.float64)
        pieces = max(1, min(len(asked), backend.chunks_for(len(asked))))
        cut = np.array_split(np.arange(len(asked)), pieces)
        tasks = [EvalTask(scenario, seeds, asked[rows], widths) for rows in cut if len(rows)]
        values = [value for part in backend.map(evaluate, tasks) for value in part]
        searcher.tell(values)
        if g % config.validate_every == 0 or g == config.finetune_generations:
            mean = np.asarray(searcher.es.mean, dtype=np.float64).copy()
            validation = run_tasks(
                [
                    RolloutTask(scenario, chunk, config.teacher, 1, mean, widths, False)
                    for chunk in split(validation_seeds(config), backend.chunks_for(1))
                ],
                backend,
            )
            success, median, efficiency = outcome(validation, scenario.max_steps)
            row = {
                "round": config.rounds + g,
                "stage": "finetune",
                "generation": g,
                "fitness_mean": float(np.mean(values)),
                "fitness_best": float(np.max(values)),
                "validation_success": success,
                "validation_median_steps": median,
                "validation_efficiency": efficiency,
                "params": mean.tolist(),
            }
            rows.append(row)
            result.curve.append(row)
            if on_row is not None:
                on_row(row)
        store.save_finetune({"searcher": searcher.state_dict(), "rows": rows})
    result.best_round = best_of(result.curve)
    chosen = result.curve[result.best_round]
    if "params" in chosen:
        result.params = np.asarray(chosen["params"], dtype=np.float64)


def _round(
    scenario: Scenario,
    config: DistillConfig,
    round_: int,
    seen: list[dict[str, np.ndarray]],
    backend: Any,
    pieces: int,
    on_task: Callable[[Any], None] | None,
) -> dict[str, np.ndarray]:
    """One round: rollouts, labels, training on everything, validation."""
    seeds = train_seeds(config, round_)
    by_oracle = oracle_driven(config, round_)
    tasks = [
        RolloutTask(scenario, chunk, config.teacher, config.label_every)
        for chunk in split(seeds[:by_oracle], pieces)
    ]
    if by_oracle < len(seeds):
        last = seen[-1]
        tasks += [
            RolloutTask(
                scenario,
                chunk,
                config.teacher,
                config.label_every,
                params=last["params"],
                widths=tuple(int(w) for w in last["widths"]),
            )
            for chunk in split(seeds[by_oracle:], pieces)
        ]
    new = run_tasks(tasks, backend, on_task)
    features = np.concatenate([*(s["features"] for s in seen), new.features])
    costs = np.concatenate([*(s["costs"] for s in seen), new.costs])
    params, widths, agreement = fit(features, costs, config, config.seed * 1000 + round_)
    validation = run_tasks(
        [
            RolloutTask(scenario, chunk, config.teacher, config.label_every, params, widths, False)
            for chunk in split(validation_seeds(config), pieces)
        ],
        backend,
        on_task,
    )
    success, median, efficiency = outcome(validation, scenario.max_steps)
    row = {
        "round": round_,
        "stage": "imitation",
        "oracle_episodes": by_oracle,
        "labels": int(costs.shape[0]),
        "agreement": agreement,
        "validation_success": success,
        "validation_median_steps": median,
        "validation_efficiency": efficiency,
    }
    return {
        "features": new.features,
        "costs": new.costs,
        "params": params,
        "widths": np.array(widths, dtype=np.int64),
        "row": np.array(json.dumps(row, sort_keys=True, allow_nan=False)),
    }


def write_curve(path: Path, curve: Sequence[dict[str, Any]]) -> None:
    """The per-round curve as CSV (atomically)."""
    lines = [",".join(CURVE_COLUMNS)]
    for row in curve:
        lines.append(",".join(_cell(row[c]) if c in row else "" for c in CURVE_COLUMNS))
    write_text_atomic(path, "\n".join(lines) + "\n")


def _cell(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def config_dict(config: DistillConfig) -> dict[str, Any]:
    out = asdict(config)
    out["hidden"] = list(config.hidden)
    return out


__all__ = [
    "CURVE_COLUMNS",
    "DistillConfig",
    "DistillResult",
    "Labelled",
    "RolloutTask",
    "RoundStore",
    "best_of",
    "branch_costs",
    "check_cost",
    "distill",
    "fit",
    "oracle_driven",
    "outcome",
    "rollout",
    "split",
    "targets_of",
    "train_seeds",
    "validation_seeds",
    "write_curve",
]
