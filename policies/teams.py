"""``coordinated``: several dogs that split the flock and spread behind it.

The rules (shares, behaviour, driving arc) are :mod:`shepherd2d.teams`'; independent
Strombom (``strombom`` with M dogs) is the baseline, every dog running the one-dog rule
on its own view.  With one dog ``coordinated`` takes the very decisions of ``strombom``.
"""

from __future__ import annotations

import numpy as np

from shepherd2d.observation import COLLECT, DRIVE, Decision, Observation
from shepherd2d.teams import own_straggler, team_decision


class CoordinatedPolicy:
    """Each dog applies Strombom's switch to its own share of the flock; drivers spread on
    the arc (see :mod:`shepherd2d.teams`)."""

    name = "coordinated"

    def __init__(self, *, drive_offset_factor: float = 1.0) -> None:
        self.drive_offset_factor = drive_offset_factor

    def __call__(self, obs: Observation) -> Decision:
        index, far = own_straggler(obs)
        behaviour = np.where(far > obs.f_n, COLLECT, DRIVE)
        return team_decision(
            obs, behaviour, straggler=index, drive_offset_factor=self.drive_offset_factor
        )
