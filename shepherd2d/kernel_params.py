"""The scenario as the compiled kernels read it: one float vector, indexed by name.

Handing the kernels one array instead of two dozen scalars keeps their call overhead
low; the ``P_*`` constants name the slots.
"""

from __future__ import annotations

import math

import numpy as np

from .scenario import Scenario

P_R_S, P_R_A, P_RHO_A, P_C, P_RHO_S, P_H, P_E, P_DELTA, P_DELTA_S, P_P_GRAZE = range(10)
P_STOP_R, P_COLLECT_OFF, P_DRIVE_OFF, P_LAMBDA, P_GOAL_X, P_GOAL_Y, P_SIZE = range(10, 17)
P_DOG_R, P_PERC_SD, P_GRAZE_REP, P_N_NEIGH, P_NOISE_MODEL, P_CLEAR_MARGIN = range(17, 23)
P_SHEEP_R = 23
N_PARAMS = 24

NOISE_INFLUENCE, NOISE_LITERAL, NOISE_HEADING, NOISE_DISPLACEMENT, NOISE_CALIBRATED = range(5)
NOISE_CODES = {
    "influence": NOISE_INFLUENCE,
    "literal": NOISE_LITERAL,
    "heading": NOISE_HEADING,
    "displacement": NOISE_DISPLACEMENT,
    "calibrated": NOISE_CALIBRATED,
}
"""Kernel code of each reading of the paper's actuation noise (docs/MODEL.md)."""

CLEARANCE_MARGIN = 1.0
"""Extra distance the dog's targets and way-points keep from obstacles (m)."""


def param_vector(scenario: Scenario) -> np.ndarray:
    """The kernels' parameter vector for ``scenario``."""
    m = scenario.model
    n = scenario.n_sheep
    prm = np.zeros(N_PARAMS)
    prm[P_R_S], prm[P_R_A] = m.r_s, m.r_a
    prm[P_RHO_A], prm[P_C], prm[P_RHO_S] = m.rho_a, m.c, m.rho_s
    prm[P_H], prm[P_E] = m.h, m.e
    prm[P_DELTA], prm[P_DELTA_S], prm[P_P_GRAZE] = m.delta, m.delta_s, m.p_graze
    prm[P_STOP_R] = m.stop_factor * m.r_a
    prm[P_COLLECT_OFF] = m.collect_offset_factor * m.r_a
    prm[P_DRIVE_OFF] = m.drive_offset_factor * m.r_a * math.sqrt(n)
    act = scenario.actuation_noise
    # 'literal' adds lambda metres to a unit vector (Eq. 15 as printed) and 'calibrated' a
    # fixed fraction of it; the other readings measure lambda in units of its own range
    # 3 * R1 (docs/MODEL.md).
    if m.noise_model == "literal":
        prm[P_LAMBDA] = m.noise_lambda(act, n)
    elif m.noise_model == "calibrated":
        prm[P_LAMBDA] = m.calibrated_gain * m.noise_lambda(act, n)
    else:
        prm[P_LAMBDA] = m.noise_gain * act
    prm[P_GOAL_X], prm[P_GOAL_Y] = scenario.goal
    prm[P_SIZE] = scenario.paddock_size
    prm[P_DOG_R] = m.dog_radius
    prm[P_SHEEP_R] = m.sheep_radius
    prm[P_PERC_SD] = scenario.perception_noise * m.perception_scale * scenario.f_n
    prm[P_GRAZE_REP] = 1.0 if m.graze_repulsion else 0.0
    prm[P_N_NEIGH] = m.n_neighbours
    prm[P_NOISE_MODEL] = NOISE_CODES[m.noise_model]
    prm[P_CLEAR_MARGIN] = CLEARANCE_MARGIN
    return prm
