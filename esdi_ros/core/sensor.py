"""The sensor's measurement y = psi(q) + optional additive Gaussian noise.

The noise is drawn from ``numpy.random.default_rng(seed)``, one draw per sample, so the
sensor node and the offline simulator produce the same sequence for the same seed.
"""
from __future__ import annotations

import numpy as np


class SensorNoise:
    """Additive N(0, std^2) noise, std = 0 draws nothing (and returns 0.0)."""

    def __init__(self, std: float = 0.0, seed: int = 0):
        self.std = float(std)
        self._rng = np.random.default_rng(int(seed))

    @classmethod
    def from_params(cls, values: dict) -> 'SensorNoise':
        return cls(values.get('noise_std', 0.0), values.get('noise_seed', 0))

    def sample(self) -> float:
        """The next draw (a node calls this once per sample)."""
        return float(self._rng.normal(0.0, self.std)) if self.std > 0 else 0.0

    def draws(self, n: int) -> np.ndarray:
        """The next n draws at once, the same numbers as n calls of :meth:`sample`
        (numpy's Generator.normal draws one value per element in order; tested); an
        empty array for std = 0 (the loop kernels then add nothing)."""
        return self._rng.normal(0.0, self.std, int(n)) if self.std > 0 else np.empty(0)
