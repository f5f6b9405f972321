"""Actor files: a policy trained by PPO (``evolve.ppo``), run everywhere a policy runs.

``--policy sb3:PATH`` names one (relative paths looked up in the current folder, then in
the package's ``policies/trained/``, as for ``nn:PATH``).  stable-baselines3 saves its
models as ``.zip`` files whose loading unpickles Python objects, i.e. runs code from the
file; that is not allowed here.  So the trainer saves only the actor -- the layers from
the observation to the action logits (or, for a Box action, to the Gaussian's mean) -- as
tensors plus JSON, and this module rebuilds the network itself:

- the file is ``torch.save`` of a plain dict (format marker, version, a JSON string of
  metadata, a dict of float32 tensors ``layer{i}.weight`` / ``layer{i}.bias``), read with
  ``torch.load(..., weights_only=True)`` and checked like a policy file
  (:mod:`policies.policy_file`: the zip archive's CRCs, the same refusal of pickled
  objects, the same bounds on the metadata) plus every tensor's name, shape, dtype and
  finiteness against the architecture in the metadata, and every metadata entry the
  trainer writes;
- the metadata names what the actor was trained on: the observation (``"paper"``,
  ``"rich"`` or ``"flock"``; for ``"flock"`` the number of dogs its input was made for,
  ``n_dogs``, which its input width must agree with), the action form (``"select"``,
  ``"parametric"`` or ``"velocity"``, the envs' ``action=``; a file without it, as every
  file written before direct control, is a selector), the decision interval, the reward,
  the architecture and activation, the noise and the training steps.  A file whose
  entries disagree with each other (an output width that is not its action's, a
  ``config`` that names another action, observation or interval) is refused.

:class:`ActorPolicy` computes the observation the env would have given
(:func:`shepherd2d.observation.rich_features` for ``"rich"``,
:func:`~shepherd2d.observation.flock_features` for ``"flock"``, clipped and rounded to
float32 as the env does) and runs the layers in float64 as explicit multiply-adds
(:mod:`policies.mlp`'s reason: an episode's action then does not depend on the batch it
shares).  A selector takes the argmax of its logits; a Box actor its mean clipped to
[-1, 1] and rounded to float32 (what SB3's deterministic ``predict`` returns and the env's
``Box(-1, 1, float32)`` holds), turned into a decision by the envs' own mappings
(:func:`shepherd2d.observation.parametric_decision`,
:func:`~shepherd2d.observation.velocity_decision`).  SB3 computes in float32, so the two
agree to float32 rounding (a selector's action except where two logits lie that close; a
test checks agreement on the states of real episodes).  Trained with ``decision_interval``
k, it decides on steps 0, k, 2k, ... of the world and holds its action in between, as the
env did (a held parametric collect choice is a rank, re-read every step, as in the env).
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from shepherd2d.fileio import format_problem, write_bytes_atomic
from shepherd2d.observation import (
    RICH_FEATURES,
    Decision,
    Observation,
    flock_feature_names,
    flock_features,
    parametric_decision,
    rich_features,
    velocity_decision,
)
from shepherd2d.teams import own_inputs, team_decision

from .errors import PolicyError
from .policy_file import _read_metadata, load_tensors, resolve_policy_path, shown_value

ACTOR_FORMAT = "shepherd2d-actor"
ACTOR_FORMAT_VERSION = 1
ACTIVATION = "softsign"
"""The hidden layers' activation (the trainer builds SB3's network with ``nn.Softsign``):
made of correctly rounded operations only, so numpy gives the same float64 on any batch
(see :mod:`policies.mlp`)."""
OBSERVATION_SIZE = {"paper": 2, "rich": len(RICH_FEATURES), "flock": len(flock_feature_names(1))}
"""Inputs per observation (``"flock"``: of one dog; each further dog adds 2)."""
ACTION_SIZE = {"select": 3, "parametric": 5, "velocity": 2}
"""Outputs per action form (the envs' ``action=``): the three behaviours' logits, or the
mean of the Gaussian over a ``Box(-1, 1, (n,))`` action."""
ACTION_OUTPUTS = {
    "select": "the behaviours",
    "parametric": "three behaviour scores, drive angle, collect choice",
    "velocity": "velocity x, velocity y",
}
N_ACTIONS = ACTION_SIZE["select"]
REWARDS = ("paper", "shaped", "potential")
"""The rewards an actor may name (``evolve-ppo --reward``)."""
MAX_LAYERS = 8
"""Most weight layers an actor file may hold."""
MAX_WIDTH = 1024
"""Widest layer an actor file may hold (the trainer's default is 64)."""
MAX_DECISION_INTERVAL = 10_000_000


def flock_dogs(inputs: int) -> int | None:
    """The number of dogs M whose flock observation has ``inputs`` columns (19 + 2 (M - 1)),
    or None when no M gives that width."""
    extra = inputs - OBSERVATION_SIZE["flock"]
    if extra < 0 or extra % 2:
        return None
    return extra // 2 + 1


def actor_bytes(layers: list[tuple[np.ndarray, np.ndarray]], metadata: Mapping[str, Any]) -> bytes:
    """The bytes of an actor file: ``layers`` are ``(weight (out, in), bias (out,))``
    pairs, stored as float32; ``metadata`` must name at least ``observation`` and
    ``decision_interval`` (architecture and activation are added)."""
    import torch

    arch = [int(layers[0][0].shape[1])] + [int(w.shape[0]) for w, _ in layers]
    meta = {"architecture": arch, "activation": ACTIVATION, **dict(metadata)}
    tensors = {}
    for i, (w, b) in enumerate(layers):
        tensors[f"layer{i}.weight"] = torch.from_numpy(np.asarray(w, dtype=np.float32).copy())
        tensors[f"layer{i}.bias"] = torch.from_numpy(np.asarray(b, dtype=np.float32).copy())
    payload = {
        "format": ACTOR_FORMAT,
        "format_version": ACTOR_FORMAT_VERSION,
        "metadata": json.dumps(meta, sort_keys=True, allow_nan=False),
        "state_dict": tensors,
    }
    _check_metadata(meta, "actor")  # what is written can be read
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return buffer.getvalue()


def save_actor(
    path: str | Path, layers: list[tuple[np.ndarray, np.ndarray]], metadata: Mapping[str, Any]
) -> None:
    """Write an actor file atomically."""
    write_bytes_atomic(path, actor_bytes(layers, metadata))


def _check_metadata(meta: dict[str, Any], where: str) -> list[int]:
    """The architecture of checked metadata, or a PolicyError naming the bad entry."""
    arch = meta.get("architecture")
    if (
        not isinstance(arch, list)
        or not 2 <= len(arch) <= MAX_LAYERS + 1
        or not all(isinstance(n, int) and not isinstance(n, bool) for n in arch)
        or not all(1 <= n <= MAX_WIDTH for n in arch)
    ):
        raise PolicyError(
            f"{where}: architecture {arch!r} is not a list of 2..{MAX_LAYERS + 1} layer "
            f"widths in [1, {MAX_WIDTH}]"
        )
    if meta.get("activation") != ACTIVATION:
        raise PolicyError(
            f"{where}: activation {meta.get('activation')!r}, expected {ACTIVATION!r}"
        )
    observation = meta.get("observation")
    if observation not in OBSERVATION_SIZE:
        raise PolicyError(
            f"{where}: observation {shown_value(observation)}, expected 'paper', 'rich' or 'flock'"
        )
    dogs = meta.get("n_dogs")
    if dogs is not None and (
        isinstance(dogs, bool) or not isinstance(dogs, int) or not 1 <= dogs <= MAX_WIDTH
    ):
        raise PolicyError(
            f"{where}: n_dogs {shown_value(dogs)} is not a whole number in [1, {MAX_WIDTH}]"
        )
    if observation == "flock":
        implied = flock_dogs(arch[0])
        if implied is None or (dogs is not None and dogs != implied):
            wanted = OBSERVATION_SIZE["flock"] + 2 * ((dogs or 1) - 1)
            raise PolicyError(
                f"{where}: {arch[0]} inputs, but observation 'flock' of "
                f"{dogs or 1} dog{'s' if (dogs or 1) > 1 else ''} has {wanted}"
                + ("" if dogs is not None else " (19 + 2 per further dog)")
            )
    else:
        if arch[0] != OBSERVATION_SIZE[observation]:
            raise PolicyError(
                f"{where}: {arch[0]} inputs, but observation {observation!r} has "
                f"{OBSERVATION_SIZE[observation]}"
            )
        if observation == "rich" and dogs not in (None, 1):
            raise PolicyError(f"{where}: n_dogs {dogs}, but observation 'rich' is of one dog")
    action = meta.get("action", "select")
    if action not in ACTION_SIZE:
        raise PolicyError(
            f"{where}: action {shown_value(action)}, expected 'select', 'parametric' or 'velocity'"
        )
    if arch[-1] != ACTION_SIZE[action]:
        raise PolicyError(
            f"{where}: {arch[-1]} outputs, expected {ACTION_SIZE[action]} "
            f"({ACTION_OUTPUTS[action]}"
            + (")" if action == "select" else f" of action {action!r})")
        )
    k = meta.get("decision_interval")
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_DECISION_INTERVAL:
        raise PolicyError(
            f"{where}: decision_interval {k!r} is not an integer in [1, {MAX_DECISION_INTERVAL}]"
        )
    for key, (ok, what) in ACTOR_METADATA_CHECKS.items():
        if key in meta and not ok(meta[key]):
            raise PolicyError(
                f"{where}: metadata {key!r} is {shown_value(meta[key])}, expected {what}"
            )
    _check_agreement(meta, where)
    return arch


AGREEING = {"observation": None, "action": "select", "decision_interval": None, "reward": None}
"""The entries the trainer writes twice, at the top and in ``config`` (with the default a
file without the top entry means): the two must agree."""


def _check_agreement(meta: dict[str, Any], where: str) -> None:
    """A PolicyError when the training settings (``config``) or the scenario name another
    observation, action form, decision interval, reward or number of dogs than the
    file's own entries (a file that lies about what it is)."""
    config = meta.get("config")
    if isinstance(config, dict):
        for key, default in AGREEING.items():
            if key not in config or (key not in meta and default is None):
                continue
            own = meta.get(key, default)
            if config[key] != own:
                raise PolicyError(
                    f"{where}: metadata 'config' names {key} {shown_value(config[key])}, "
                    f"but the file's {key} is {shown_value(own)}"
                )
    scenario = meta.get("scenario")
    dogs = meta.get("n_dogs")
    if (
        isinstance(scenario, dict)
        and dogs is not None
        and "n_dogs" in scenario
        and scenario["n_dogs"] != dogs
    ):
        raise PolicyError(
            f"{where}: metadata 'scenario' has {shown_value(scenario['n_dogs'])} dogs, "
            f"but the file's n_dogs is {dogs}"
        )


def _count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


ACTOR_METADATA_CHECKS: dict[str, tuple[Any, str]] = {
    "noise": (
        lambda v: (
            isinstance(v, dict)
            and all(
                isinstance(v.get(k), (int, float))
                and not isinstance(v.get(k), bool)
                and 0.0 <= v[k] <= 1.0
                for k in ("actuation", "perception")
            )
        ),
        "actuation and perception levels in [0, 1]",
    ),
    "reward": (lambda v: v in REWARDS, ", ".join(REWARDS[:-1]) + f" or {REWARDS[-1]}"),
    "env_steps": (_count, "a whole number >= 0"),
    "decisions": (_count, "a whole number >= 0"),
    "config": (lambda v: isinstance(v, dict), "the training settings"),
    "scenario": (lambda v: isinstance(v, dict), "a scenario"),
    "trainer": (lambda v: isinstance(v, str), "a name"),
}
"""What the trainer (:func:`evolve.core.ppo.train`) writes under each further metadata key:
checked when present (an actor file made by hand may leave them out)."""


def read_actor_file(path: str | Path) -> tuple[list[tuple[np.ndarray, np.ndarray]], dict]:
    """The layers (float64 copies of the stored float32) and metadata of an actor file;
    :class:`PolicyError` (one line) for anything unusable."""
    import torch

    p = Path(path)
    where = str(path)
    payload = load_tensors(p, where, "actor file")
    problem = format_problem(
        payload, marker=ACTOR_FORMAT, version=ACTOR_FORMAT_VERSION, what="shepherd2d actor file"
    )
    if problem is not None:
        raise PolicyError(f"{where}: {problem}")
    meta = _read_metadata(payload.get("metadata"), where)
    arch = _check_metadata(meta, where)
    tensors = payload.get("state_dict")
    if not isinstance(tensors, dict):
        raise PolicyError(f"{where}: no state_dict of tensors")
    shapes = {}
    for i in range(len(arch) - 1):
        shapes[f"layer{i}.weight"] = (arch[i + 1], arch[i])
        shapes[f"layer{i}.bias"] = (arch[i + 1],)
    extra = sorted(str(k) for k in set(tensors) - set(shapes))
    if extra:
        raise PolicyError(f"{where}: unexpected tensor {extra[0]!r}")
    arrays: dict[str, np.ndarray] = {}
    for name, shape in shapes.items():
        t = tensors.get(name)
        if not isinstance(t, torch.Tensor):
            raise PolicyError(f"{where}: missing tensor {name!r}")
        if type(t) is not torch.Tensor or t.layout != torch.strided or t.is_quantized:
            raise PolicyError(f"{where}: tensor {name!r} is not a dense tensor of numbers")
        if t.device.type != "cpu":
            raise PolicyError(f"{where}: tensor {name!r} is on {t.device.type}, expected cpu")
        if tuple(t.shape) != shape:
            raise PolicyError(
                f"{where}: tensor {name!r} has shape {tuple(t.shape)}, expected {shape}"
            )
        if t.dtype != torch.float32:
            raise PolicyError(f"{where}: tensor {name!r} is {t.dtype}, expected torch.float32")
        arr = t.detach().numpy().astype(np.float64)
        if not np.all(np.isfinite(arr)):
            raise PolicyError(f"{where}: tensor {name!r} has non-finite values")
        arrays[name] = arr
    layers = [(arrays[f"layer{i}.weight"], arrays[f"layer{i}.bias"]) for i in range(len(arch) - 1)]
    return layers, meta


def actor_logits(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray) -> np.ndarray:
    """``(..., in)`` -> ``(..., n)`` outputs in float64 (a selector's 3 logits, a Box
    actor's n means): each unit ``b + w_0 x_0 + w_1 x_1 + ...`` in that order, softsign
    between layers; elementwise, so batch-independent."""
    h = np.asarray(x, dtype=np.float64)
    last = len(layers) - 1
    for depth, (w, b) in enumerate(layers):
        acc = b + w[:, 0] * h[..., 0:1]
        for i in range(1, w.shape[1]):
            acc = acc + w[:, i] * h[..., i : i + 1]
        if depth < last:
            acc = acc / (1.0 + np.abs(acc))
        h = acc
    return h


def box_action(outputs: np.ndarray) -> np.ndarray:
    """A Box actor's action from its outputs (the Gaussian's mean): clipped to [-1, 1] and
    rounded to float32, as SB3's deterministic ``predict`` returns it and the env's
    ``Box(-1, 1, float32)`` holds it (every entry then lies in the box the env checks),
    as float64 for the mappings."""
    return np.clip(outputs, -1.0, 1.0).astype(np.float32).astype(np.float64)


class ActorPolicy:
    """A trained actor as a :class:`~shepherd2d.observation.Policy`, its action held for
    ``decision_interval`` steps.  A selector (``action="select"``, every file without an
    action) takes the argmax of its logits (a tie goes to the lower index), a collecting
    dog fetching the furthest perceived sheep (the env's collect; several dogs: the team's
    rule, as the PettingZoo env applies it); a Box actor (``"parametric"``,
    ``"velocity"``) its clipped mean (:func:`box_action`), which the envs' own mapping
    turns into the decision (drive angle and collect index, or the velocity)."""

    def __init__(
        self,
        layers: list[tuple[np.ndarray, np.ndarray]],
        metadata: Mapping[str, Any],
        *,
        name: str = "sb3",
    ) -> None:
        self.layers = [(np.ascontiguousarray(w), np.ascontiguousarray(b)) for w, b in layers]
        self.metadata = dict(metadata)
        self.name = name
        self.observation = str(self.metadata["observation"])
        self.action = str(self.metadata.get("action", "select"))
        self.decision_interval = int(self.metadata["decision_interval"])
        inputs = int(self.layers[0][0].shape[1])
        self.n_dogs: int | None = {"rich": 1, "flock": flock_dogs(inputs)}.get(self.observation)
        """The dogs its input was made for (None: the paper's view, any number of dogs)."""
        self._held: np.ndarray | None = None

    def check_dogs(self, n_dogs: int) -> None:
        """A PolicyError unless the actor's observation can be made for ``n_dogs`` dogs
        (the rich observation is of one dog, the flock observation's width counts them)."""
        if self.n_dogs is None or n_dogs == self.n_dogs:
            return
        trained = "one dog" if self.n_dogs == 1 else f"{self.n_dogs} dogs"
        raise PolicyError(
            f"policy {self.name}: trained on the {self.observation} observation of {trained}; "
            f"this world has {n_dogs} dogs"
        )

    def cost(self, n_episodes: int, n_dogs: int) -> tuple[int, float]:
        """No cost beyond the episodes (:func:`policies.policy_cost`); the commands ask
        before they start, so a world of another number of dogs than its observation
        was made for is refused then (:meth:`check_dogs`)."""
        self.check_dogs(n_dogs)
        return 0, 0.0

    def inputs(self, obs: Observation) -> np.ndarray:
        """(K, M, F) what the env would have observed, as float32 (the paper's and the
        rich observation in [0, 1], the flock's in [-1, 1]; with several dogs and the
        paper's observation, each dog's own view, as the shared evolved network takes
        it)."""
        self.check_dogs(obs.dogs.shape[1])
        if self.observation == "flock":
            return np.clip(flock_features(obs), -1.0, 1.0).astype(np.float32)
        # rich: one dog's; paper: each dog's own view (one dog: the paper's two features)
        x = rich_features(obs) if self.observation == "rich" else own_inputs(obs)[1]
        return np.clip(x, 0.0, 1.0).astype(np.float32)

    def choose(self, obs: Observation) -> np.ndarray:
        """The actor's action now (no holding): (K, M) argmax behaviours of a selector,
        (K, M, n) float64 Box actions (:func:`box_action`) of a Box actor."""
        outputs = actor_logits(self.layers, self.inputs(obs))
        if self.action == "select":
            return outputs.argmax(axis=-1).astype(np.int64)
        return box_action(outputs)

    def decide(self, obs: Observation, action: np.ndarray) -> Decision:
        """The decision ``action`` (of :meth:`choose`'s form) gives at ``obs``: the envs'
        mapping of the action form, read from the present observation."""
        if self.action == "parametric":
            return parametric_decision(action, obs)
        if self.action == "velocity":
            return velocity_decision(action)
        if obs.dogs.shape[1] == 1:
            return Decision(behaviour=action, collect_index=obs.furthest)
        return team_decision(obs, action, straggler=own_inputs(obs)[0])

    def __call__(self, obs: Observation) -> Decision:
        shape = obs.d_far_gcm.shape
        due = obs.step % self.decision_interval == 0
        if due or self._held is None or self._held.shape[:2] != shape:
            self._held = self.choose(obs)
        return self.decide(obs, self._held.copy())


def load_actor(spec: str) -> ActorPolicy:
    """The :class:`ActorPolicy` of ``sb3:SPEC``."""
    if spec == "":
        raise PolicyError("sb3:: give an actor file, e.g. sb3:ppo-noise-0.5.pt")
    real = resolve_policy_path(spec) if not _looks_numeric(spec) else Path(spec)
    if not real.is_absolute() and not real.exists():
        raise PolicyError(
            f"{spec}: no such actor file (looked in the current folder and in the "
            f"package's policies/trained/)"
        )
    layers, meta = read_actor_file(real)
    return ActorPolicy(layers, meta, name=f"sb3:{spec}")


def _looks_numeric(spec: str) -> bool:
    """``resolve_policy_path`` reads numbers as evolved-network levels; an actor has none."""
    try:
        float(spec.removeprefix("noise-"))
    except ValueError:
        return False
    return True


__all__ = [
    "ACTION_SIZE",
    "ACTIVATION",
    "ACTOR_FORMAT",
    "ACTOR_FORMAT_VERSION",
    "OBSERVATION_SIZE",
    "ActorPolicy",
    "actor_bytes",
    "actor_logits",
    "box_action",
    "flock_dogs",
    "load_actor",
    "read_actor_file",
    "save_actor",
]
