"""The policy network as a torch module: the twin of :mod:`policies.mlp` that policy files
store the state dict of.

This module imports torch at the top, and only :mod:`policies.policy_file` (when a file is
read or written) and code that asks for :class:`QNetwork` import it: torch takes seconds
to load, and episodes, evolution and the sweep never need it.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .mlp import ARCHITECTURE, N_PARAMS, flatten, unflatten


class QNetwork(nn.Module):
    """The same network as a torch module (fc1, fc2, fc3 ``nn.Linear`` layers).

    ``forward`` uses the same explicit multiply-add order as
    :class:`policies.mlp.BatchedMLP`, so in float64 it gives bit-identical Q-values; its
    ``state_dict`` is what policy files store.
    """

    def __init__(self) -> None:
        super().__init__()
        a = ARCHITECTURE
        self.fc1 = nn.Linear(a[0], a[1], dtype=torch.float64)
        self.fc2 = nn.Linear(a[1], a[2], dtype=torch.float64)
        self.fc3 = nn.Linear(a[2], a[3], dtype=torch.float64)

    @classmethod
    def from_params(cls, params: np.ndarray) -> QNetwork:
        net = cls()
        net.load_state_dict(state_dict(params))
        return net

    def to_params(self) -> np.ndarray:
        return flatten({k: v.detach().cpu().numpy() for k, v in self.state_dict().items()})

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x.to(torch.float64)
        layers = (self.fc1, self.fc2, self.fc3)
        for depth, layer in enumerate(layers):
            w, b = layer.weight, layer.bias
            acc = b + w[:, 0] * h[..., 0:1]
            for i in range(1, w.shape[1]):
                acc = acc + w[:, i] * h[..., i : i + 1]
            if depth < len(layers) - 1:
                acc = acc / (1.0 + acc.abs())
            h = acc
        return h


def state_dict(params: np.ndarray) -> dict[str, torch.Tensor]:
    """Named float64 tensors of one 135-vector (copies: the tensors own their memory)."""
    named = unflatten(np.asarray(params, dtype=np.float64).reshape(N_PARAMS))
    return {k: torch.from_numpy(v.copy()) for k, v in named.items()}


__all__ = ["QNetwork", "state_dict"]
