"""Dog policies: given the batched observation, a behaviour per dog.

A policy is any callable ``policy(obs: Observation) -> Decision`` with a ``name``
(and, if it reads the simulator's true state, a ``bind(world)``: ``lookahead``).
``get_policy`` turns the names used on the command line into policies.
"""

from __future__ import annotations

from shepherd2d.observation import Decision, Observation, Policy

from .errors import PolicyError
from .heuristics import CadSheepPolicy, ConstantPolicy, StrombomPolicy, constant
from .lookahead import ORACLE_NOTE, LookaheadPolicy, parse_lookahead
from .teams import CoordinatedPolicy

HEURISTICS = ("strombom", "cadsheep", "coordinated", "drive", "collect", "rest")
ORACLES = ("lookahead[:horizon=H,every=E]",)
"""Policies that read the simulator's true state (upper-bound references, not dogs)."""
ORACLE_KINDS = tuple(o.partition("[")[0] for o in ORACLES)
"""The names :data:`ORACLES` start with (before any ``:options``)."""


def is_oracle(name: str) -> bool:
    """Whether the policy ``name`` is one of :data:`ORACLES` (reads the true state)."""
    return name.partition(":")[0] in ORACLE_KINDS


def get_policy(name: str) -> Policy:
    """``strombom``, ``cadsheep``, ``coordinated``, ``drive``, ``collect``, ``rest``,
    ``lookahead[:horizon=H,every=E]`` (the oracle, :mod:`policies.lookahead`: it reads the
    true state, an upper-bound reference, not a deployable dog), ``nn:PATH`` (an evolved
    network), ``learned:LEVEL`` or ``learned:PATH`` (the dog distilled from the oracle,
    :mod:`policies.learned`), ``sb3:PATH`` (a PPO actor, :mod:`policies.actor`) or a user's
    ``module.path:Name`` (:mod:`policies.user`)."""
    if name == "strombom":
        return StrombomPolicy()
    if name == "cadsheep":
        return CadSheepPolicy()
    if name == "coordinated":
        return CoordinatedPolicy()
    if name in ("drive", "collect", "rest"):
        return constant(name)
    if name == "lookahead" or name.startswith("lookahead:"):
        return parse_lookahead(name)
    if name.startswith("sb3:"):
        from .actor import load_actor  # a PPO actor file (evolve.ppo): tensors + JSON

        return load_actor(name.removeprefix("sb3:"))
    if name.startswith("learned:"):
        from .learned import load_learned  # the distilled dog (evolve.distill)

        return load_learned(name.removeprefix("learned:"))
    if name.startswith("nn:"):
        from .policy_file import load_policy  # torch is imported only when a network is used

        return load_policy(name.removeprefix("nn:"))
    if ":" in name:
        from .user import load_user_policy

        return load_user_policy(name)
    raise PolicyError(
        f"policy: unknown policy {name!r} (known: {', '.join(HEURISTICS + ORACLES)}, "
        "nn:PATH, learned:LEVEL, learned:PATH, sb3:PATH, module.path:Name)"
    )


def policy_cost(policy: Policy, n_episodes: int, n_dogs: int) -> tuple[int, float]:
    """What driving ``n_episodes`` episodes of ``n_dogs`` dogs with ``policy`` costs beyond
    the episodes themselves: the episodes of any scratch world it builds and how many
    batched env-steps it runs per env-step (``(0, 0.0)`` for a policy that only reads its
    observation; a policy says otherwise with a ``cost(n_episodes, n_dogs)`` method, as the
    lookahead oracle does).  Commands check both before they start."""
    cost = getattr(policy, "cost", None)
    if cost is None:
        return 0, 0.0
    scratch, per_step = cost(n_episodes, n_dogs)
    return int(scratch), float(per_step)


__all__ = [
    "HEURISTICS",
    "ORACLES",
    "ORACLE_KINDS",
    "ORACLE_NOTE",
    "CadSheepPolicy",
    "ConstantPolicy",
    "CoordinatedPolicy",
    "Decision",
    "LookaheadPolicy",
    "Observation",
    "Policy",
    "PolicyError",
    "StrombomPolicy",
    "get_policy",
    "is_oracle",
    "policy_cost",
]
