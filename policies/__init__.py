"""Dog policies: given the batched observation, a behaviour per dog.

A policy is any callable ``policy(obs: Observation) -> Decision`` with a ``name``.
``get_policy`` turns the names used on the command line into policies.
"""

from __future__ import annotations

from shepherd2d.observation import Decision, Observation, Policy

from .errors import PolicyError
from .heuristics import CadSheepPolicy, ConstantPolicy, StrombomPolicy, constant
from .teams import CoordinatedPolicy

HEURISTICS = ("strombom", "cadsheep", "coordinated", "drive", "collect", "rest")


def get_policy(name: str) -> Policy:
    """``strombom``, ``cadsheep``, ``coordinated``, ``drive``, ``collect``, ``rest``,
    ``nn:PATH`` (an evolved network), ``sb3:PATH`` (a PPO actor, :mod:`policies.actor`)
    or a user's ``module.path:Name`` (:mod:`policies.user`)."""
    if name == "strombom":
        return StrombomPolicy()
    if name == "cadsheep":
        return CadSheepPolicy()
    if name == "coordinated":
        return CoordinatedPolicy()
    if name in ("drive", "collect", "rest"):
        return constant(name)
    if name.startswith("sb3:"):
        from .actor import load_actor  # a PPO actor file (evolve.ppo): tensors + JSON

        return load_actor(name.removeprefix("sb3:"))
    if name.startswith("nn:"):
        from .policy_file import load_policy  # torch is imported only when a network is used

        return load_policy(name.removeprefix("nn:"))
    if ":" in name:
        from .user import load_user_policy

        return load_user_policy(name)
    raise PolicyError(
        f"policy: unknown policy {name!r} (known: {', '.join(HEURISTICS)}, nn:PATH, "
        "sb3:PATH, module.path:Name)"
    )


__all__ = [
    "HEURISTICS",
    "CadSheepPolicy",
    "ConstantPolicy",
    "CoordinatedPolicy",
    "Decision",
    "Observation",
    "Policy",
    "PolicyError",
    "StrombomPolicy",
    "get_policy",
]
