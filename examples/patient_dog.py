"""A policy of your own: python -m shepherd2d episode --policy examples.patient_dog:PatientDog"""

import numpy as np

from shepherd2d.observation import COLLECT, DRIVE, REST, Decision, Observation


class PatientDog:
    """Collect only clear stragglers; rest while a tight flock walks on ahead of the dog."""

    name = "patient"

    def __call__(self, obs: Observation) -> Decision:
        behaviour = np.where(obs.d_far_gcm > 1.5 * obs.f_n, COLLECT, DRIVE)  # (K, M)
        dog_to_gcm = np.linalg.norm(obs.dogs - obs.gcm, axis=-1)  # (K, M)
        tight_and_close = (obs.d_far_gcm < obs.f_n) & (dog_to_gcm < obs.f_n)
        behaviour = np.where(tight_and_close, REST, behaviour)
        return Decision(behaviour=behaviour, collect_index=obs.furthest)
