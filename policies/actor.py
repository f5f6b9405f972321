"""Actor files: a policy trained by PPO (``evolve.ppo``), run everywhere a policy runs.

``--policy sb3:PATH`` names one (relative paths looked up in the current folder, then in
the package's ``policies/trained/``, as for ``nn:PATH``).  stable-baselines3 saves its
models as ``.zip`` files whose loading unpickles Python objects, i.e. runs code from the
file; that is not allowed here.  So the trainer saves only the actor -- the layers from
the observation to the action logits -- as tensors plus JSON, and this module rebuilds
the network itself:

- the file is ``torch.save`` of a plain dict (format marker, version, a JSON string of
  metadata, a dict of float32 tensors ``layer{i}.weight`` / ``layer{i}.bias``), read with
  ``torch.load(..., weights_only=True)`` and checked like a policy file
  (:mod:`policies.policy_file`: the zip archive's CRCs, the same refusal of pickled
  objects, the same bounds on the metadata) plus every tensor's name, shape, dtype and
  finiteness against the architecture in the metadata, and every metadata entry the
  trainer writes;
- the metadata names what the actor was trained on: the observation (``"paper"`` or
  ``"rich"``), the decision interval, the reward, the architecture and activation, the
  noise and the training steps.

:class:`ActorPolicy` computes the observation the env would have given
(:func:`shepherd2d.observation.rich_features` for ``"rich"``, clipped to [0, 1] and
rounded to float32 as the env does) and runs the layers in float64 as explicit
multiply-adds (:mod:`policies.mlp`'s reason: an episode's action then does not depend on
the batch it shares).  SB3 computes in float32, so the two agree on the action except
where two logits lie within float32 rounding of each other (a test checks agreement on
the states of real episodes).  Trained with ``decision_interval`` k, it decides on
steps 0, k, 2k, ... of the world and holds its choice in between, as the env did.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from shepherd2d.fileio import format_problem, write_bytes_atomic
from shepherd2d.observation import RICH_FEATURES, Decision, Observation, rich_features
from shepherd2d.teams import own_inputs, team_decision

from .errors import PolicyError
from .policy_file import _read_metadata, load_tensors, resolve_policy_path, shown_value

ACTOR_FORMAT = "shepherd2d-actor"
ACTOR_FORMAT_VERSION = 1
ACTIVATION = "softsign"
"""The hidden layers' activation (the trainer builds SB3's network with ``nn.Softsign``):
made of correctly rounded operations only, so numpy gives the same float64 on any batch
(see :mod:`policies.mlp`)."""
OBSERVATION_SIZE = {"paper": 2, "rich": len(RICH_FEATURES)}
N_ACTIONS = 3
MAX_LAYERS = 8
"""Most weight layers an actor file may hold."""
MAX_WIDTH = 1024
"""Widest layer an actor file may hold (the trainer's default is 64)."""
MAX_DECISION_INTERVAL = 10_000_000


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
        raise PolicyError(f"{where}: observation {observation!r}, expected 'paper' or 'rich'")
    if arch[0] != OBSERVATION_SIZE[observation]:
        raise PolicyError(
            f"{where}: {arch[0]} inputs, but observation {observation!r} has "
            f"{OBSERVATION_SIZE[observation]}"
        )
    if arch[-1] != N_ACTIONS:
        raise PolicyError(f"{where}: {arch[-1]} outputs, expected {N_ACTIONS} (the behaviours)")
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
    return arch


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
    "reward": (lambda v: v in ("paper", "shaped"), "paper or shaped"),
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
    """``(..., in)`` -> ``(..., 3)`` logits in float64: each unit ``b + w_0 x_0 + w_1 x_1
    + ...`` in that order, softsign between layers; elementwise, so batch-independent."""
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


class ActorPolicy:
    """A trained actor as a :class:`~shepherd2d.observation.Policy`: the argmax of its
    logits (a tie goes to the lower index), held for ``decision_interval`` steps; a
    collecting dog fetches the furthest perceived sheep (the env's collect)."""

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
        self.decision_interval = int(self.metadata["decision_interval"])
        self._held: np.ndarray | None = None

    def inputs(self, obs: Observation) -> np.ndarray:
        """(K, M, F) what the env would have observed, as float32 values in [0, 1] (with
        several dogs and the paper's observation, each dog's own view, as the shared
        evolved network takes it)."""
        if self.observation == "rich":
            if obs.dogs.shape[1] != 1:
                raise PolicyError(
                    f"policy {self.name}: trained on the rich observation of one dog; this "
                    f"world has {obs.dogs.shape[1]} dogs"
                )
            x = rich_features(obs)
        else:
            x = own_inputs(obs)[1]  # one dog: the paper's features, the very same arrays
        return np.clip(x, 0.0, 1.0).astype(np.float32)

    def choose(self, obs: Observation) -> np.ndarray:
        """(K, M) the actor's argmax behaviour now (no holding)."""
        return actor_logits(self.layers, self.inputs(obs)).argmax(axis=-1).astype(np.int64)

    def __call__(self, obs: Observation) -> Decision:
        shape = obs.d_far_gcm.shape
        due = obs.step % self.decision_interval == 0
        if due or self._held is None or self._held.shape != shape:
            self._held = self.choose(obs)
        if shape[1] == 1:
            return Decision(behaviour=self._held.copy(), collect_index=obs.furthest)
        return team_decision(obs, self._held.copy(), straggler=own_inputs(obs)[0])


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
    "ACTIVATION",
    "ACTOR_FORMAT",
    "ACTOR_FORMAT_VERSION",
    "ActorPolicy",
    "actor_bytes",
    "actor_logits",
    "load_actor",
    "read_actor_file",
    "save_actor",
]
