"""Policies written by users: ``--policy module.path:Name``.

``Name`` is a class (made with no arguments) or a function in an importable module (the
current folder is on the path with ``python -m``).  The protocol is the simulator's
(:class:`shepherd2d.observation.Policy`): the batched :class:`Observation` in, and out
either a :class:`Decision` or a (K, M) array of behaviour codes (0 drive, 1 collect,
2 rest; a collecting dog then fetches the furthest sheep).  Whatever the policy raises or
returns wrongly is reported as one :class:`PolicyError` line naming it.

Unlike a policy *file*, which never runs code (:mod:`policies.policy_file`), this imports
the user's module: it is their code, run on purpose.
"""

from __future__ import annotations

import importlib
import inspect
import re
from typing import Any

import numpy as np

from shepherd2d.observation import Decision, Observation

from .errors import PolicyError

SPEC = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


class UserPolicy:
    """A user's callable, checked at every step."""

    def __init__(self, spec: str, fn: Any, name: str) -> None:
        self.spec = spec
        self._fn = fn
        self.name = name

    def __call__(self, obs: Observation) -> Decision:
        try:
            out = self._fn(obs)
        except Exception as exc:  # their bug, reported as one line
            raise PolicyError(f"policy {self.spec}: raised {type(exc).__name__}: {exc}") from None
        decision = out
        if not isinstance(out, Decision):
            try:
                decision = Decision(behaviour=np.asarray(out))
            except Exception:  # e.g. a ragged list
                raise PolicyError(
                    f"policy {self.spec}: returned {type(out).__name__}, expected a Decision "
                    "or a (K, M) array of behaviour codes"
                ) from None
        k, m, n = obs.perceived.shape[:3]
        try:
            decision.checked(n_episodes=k, n_dogs=m, n_sheep=n, active=obs.active)
        except ValueError as exc:
            raise PolicyError(f"policy {self.spec}: {exc}") from None
        return decision


def load_user_policy(spec: str) -> UserPolicy:
    """The policy ``module.path:Name`` names, or a :class:`PolicyError`."""
    if not SPEC.match(spec):
        raise PolicyError(f"policy: expected module.path:Name, got {spec!r}")
    module_name, attr = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:
        raise PolicyError(
            f"policy {spec}: cannot import {module_name!r} ({type(exc).__name__}: {exc})"
        ) from None
    target = getattr(module, attr, None)
    if target is None:
        raise PolicyError(f"policy {spec}: module {module_name!r} has no {attr!r}")
    if inspect.isclass(target):
        try:
            target = target()
        except Exception as exc:
            raise PolicyError(
                f"policy {spec}: {attr}() failed ({type(exc).__name__}: {exc}); a policy "
                "class must be constructible with no arguments"
            ) from None
    if not callable(target):
        raise PolicyError(f"policy {spec}: {attr} is not callable")
    name = getattr(target, "name", None)
    return UserPolicy(spec, target, name if isinstance(name, str) and name else attr)
