"""The neuro-evolved dog policy, as one import for outside users and the docs.

The pieces live in one module each: :mod:`policies.mlp` (the network and the batched,
reproducible forward pass), :mod:`policies.torch_net` (its torch twin, imported on first
use of ``QNetwork`` because torch loads slowly) and :mod:`policies.policy_file` (policy
files).  This module only re-exports them.
"""

from __future__ import annotations

from typing import Any

from .mlp import (
    ACTIONS,
    ACTIVATION,
    ARCHITECTURE,
    INPUT_SCALE,
    INPUTS,
    N_PARAMS,
    TENSOR_SHAPES,
    BatchedMLP,
    NeuralPolicy,
    flatten,
    init_params,
    init_scales,
    unflatten,
)
from .policy_file import (
    FILE_FORMAT,
    FILE_FORMAT_VERSION,
    load_policy,
    policy_bytes,
    read_policy_file,
    resolve_policy_path,
    save_policy,
    trained_dir,
)


def __getattr__(name: str) -> Any:  # torch is imported only when QNetwork is asked for
    if name == "QNetwork":
        from .torch_net import QNetwork

        return QNetwork
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ACTIONS",
    "ACTIVATION",
    "ARCHITECTURE",
    "FILE_FORMAT",
    "FILE_FORMAT_VERSION",
    "INPUTS",
    "INPUT_SCALE",
    "N_PARAMS",
    "TENSOR_SHAPES",
    "BatchedMLP",
    "NeuralPolicy",
    "flatten",
    "init_params",
    "init_scales",
    "load_policy",
    "policy_bytes",
    "read_policy_file",
    "resolve_policy_path",
    "save_policy",
    "trained_dir",
    "unflatten",
]
