"""Random steering pairs in the four regimes of the global-optimum sweep."""
import numpy as np

REGIMES = ("nominal", "scaled_1e-3", "scaled_1e3", "nearby", "fast")


def pairs(model, kind, regime, count, rng):
    """(x0, target) arrays; targets are full states for 'fixed', x1 otherwise."""
    n, samp = model.n, model.sampled
    pos = np.zeros(n, bool)
    pos[samp] = True
    scale = np.where(pos, 10.0, 1.0)
    x0 = rng.uniform(-1, 1, (count, n)) * scale
    x1 = rng.uniform(-1, 1, (count, n)) * scale
    if regime == "scaled_1e-3":
        x0, x1 = x0 * 1e-3, x1 * 1e-3
    elif regime == "scaled_1e3":
        x0, x1 = x0 * 1e3, x1 * 1e3
    elif regime == "nearby":
        x1 = x0 + rng.uniform(-1, 1, (count, n)) * np.where(pos, 2.0, 0.5)
    elif regime == "fast":
        x0 = x0 * np.where(pos, 0.1, 20.0)
        x1 = x1 * np.where(pos, 0.1, 20.0)
    target = x1 if kind == "fixed" else x1[:, samp]
    return x0, target
