"""The values an NLP solve takes and gives: a warm start (`NlpGuess`) and a solved edge
(`NlpEdge`); shared by the solver (`kinorrt.nlp.solver`) and the checks (`kinorrt.nlp.verify`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NlpGuess:
    """Initial guess: tf and states X (T, n), controls U (T, m) sampled at times t (T,) in
    [0, tf] (None: the solver grid linspace(0, tf, N + 1)). Resampled linearly onto the grid."""
    tf: float
    X: np.ndarray
    U: np.ndarray
    t: np.ndarray | None = None


@dataclass(frozen=True)
class NlpEdge:
    """Result of one NLP solve.

    cost = running + penalty; running = tf + control energy. t (N+1,) the grid, X (N+1, n)
    node states, U (N+1, m) node controls of the piecewise-linear control (see `control`).
    status is ipopt's return status (or the error text); iterations and seconds of this solve.
    """
    success: bool
    status: str
    kind: str
    tf: float
    cost: float
    running: float
    penalty: float
    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    iterations: int
    seconds: float

    @property
    def xf(self) -> np.ndarray:
        return self.X[-1]

    def control(self, t) -> np.ndarray:
        """u at times t (T,) -> (T, m), linear between the nodes."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([np.interp(t, self.t, self.U[:, j]) for j in range(self.U.shape[1])],
                        axis=1)
