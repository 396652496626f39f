"""The Karaman-Frazzoli rewiring radius of the converging planner ``kino-informed``.

``r(n) = min(eta, gamma (log n / n)^(1/d))`` (eta the problem's constant Near radius:
Karaman and Frazzoli allow any fixed cap) with
``gamma = GAMMA_FACTOR * 2 (1 + 1/d)^(1/d) (mu / zeta_d)^(1/d)``, d the sampled dimension,
zeta_d the unit d-ball's volume: Karaman and Frazzoli's (2011) threshold for asymptotic
optimality of RRT*, with a 10% margin. mu is the measure of the space the samples are
drawn from: the sampling box of the sampled subspace (>= the free space's) until a
solution exists, then the free informed set, as in Gammell et al.'s Informed RRT* (2014),
whose radius uses the informed subset's measure: ``mu = share * box``, share an upper
bound of the fraction of the box's draws that are free and informed
(`InformedSpace.informed_share`: about three standard deviations above the count of the
draws at the current c*, never above the share at a higher c*). On di2d share is about
0.52 from the first solution on, so r is 0.72x the box's.
"""
from __future__ import annotations

import math

import numpy as np

GAMMA_FACTOR = 1.1     # gamma above the Karaman-Frazzoli threshold


def unit_ball_volume(d: int) -> float:
    return math.pi ** (d / 2) / math.gamma(d / 2 + 1)


def kf_gamma(measure: float, d: int, factor: float = GAMMA_FACTOR) -> float:
    """``factor`` times Karaman and Frazzoli's RRT* threshold
    ``2 (1 + 1/d)^(1/d) (measure / zeta_d)^(1/d)``."""
    return factor * 2.0 * (1.0 + 1.0 / d) ** (1.0 / d) * \
        (measure / unit_ball_volume(d)) ** (1.0 / d)


class KaramanFrazzoliRadius:
    """``r(n) = min(cap, gamma (log n / n)^(1/d))`` (see the module doc); with ``fraction``
    (a callable: an upper bound of the share of the box that is free and informed, in
    (0, 1]) gamma is that of the measure ``fraction() * box``."""

    def __init__(self, lower, upper, cap: float, fraction=None):
        width = np.asarray(upper, float) - np.asarray(lower, float)
        self.d = len(width)
        self.measure = float(np.prod(width))
        self.gamma = kf_gamma(self.measure, self.d)
        self.cap = float(cap)
        self.fraction = fraction
        self._f, self._g = 1.0, self.gamma      # the last fraction and its gamma
        self._n, self._r = -1, self.cap         # the last n and its radius

    def __call__(self, n: int) -> float:
        if n < 2:
            return self.cap
        gamma = self.gamma
        if self.fraction is not None:
            f = self.fraction()
            if f != self._f:
                self._f, self._g = f, self.gamma * f ** (1.0 / self.d)
                self._n = -1
            gamma = self._g
        if n != self._n:             # the same n (an iteration that added no node): cached
            self._n, self._r = n, min(self.cap, gamma * (math.log(n) / n) ** (1.0 / self.d))
        return self._r
