"""Unstable models not in the repository and the scaled frame's search built for them from
the generator's pieces (what SCALED_FRAME would emit), for the frame's tests."""
import casadi as ca
import numpy as np

from kinorrt.codegen import modal, walk_frame
from kinorrt.codegen import walk as cwalk
from kinorrt.codegen.expo import _Modal
from kinorrt.codegen.spec import load_spec, parse_spec
from reference import NumericModel

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]

# an upright pendulum (eigenvalues +-3.13), an unstable spiral with drift (0.3 +- 2i, no
# stable part), a mixed 6-state model (upright pendulum, damped oscillator, double
# integrator, two inputs), two upright pendulums with two coupled inputs and off-diagonal R
SPECS = {
    "twin_pend": {"name": "twin_pend", "state": ["th1", "th2", "om1", "om2"],
                  "input": ["u1", "u2"],
                  "A": [[0, 0, 1, 0], [0, 0, 0, 1], [9.81, 0, 0, 0], [0, 14.7, 0, 0]],
                  "B": [[0, 0], [0, 0], [1, 0.3], [0.2, 1]], "R": [[1, 0.3], [0.3, 2]],
                  "sampled": ["th1", "th2"], "free": ["om1", "om2"]},
    "pendulum_up": {"name": "pendulum_up", "state": ["th", "om"], "input": ["u"],
                    "A": [[0, 1], [9.81, 0]], "B": [[0], [1]], "R": [[1]],
                    "sampled": ["th"], "free": ["om"]},
    "spiral_up": {"name": "spiral_up", "state": ["x", "y"], "input": ["u"],
                  "A": [[0.3, -2], [2, 0.3]], "B": [[0], [1]], "R": [[2]],
                  "c": [0.5, -0.2], "sampled": ["x"], "free": ["y"]},
    "mixed6": {"name": "mixed6", "state": ["th", "p", "q", "om", "v", "w"],
               "input": ["u1", "u2"],
               "A": [[0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1],
                     [9.81, 0, 0, 0, 0, 0], [0, -4, 0, 0, -0.5, 0], [0, 0, 0, 0, 0, 0]],
               "B": [[0, 0], [0, 0], [0, 0], [1, 0], [0.5, 1], [0, 1]],
               "R": [[1, 0], [0, 0.5]], "sampled": ["th", "p", "q"], "free": ["om", "v", "w"]},
}
# mixed6 with a drift c on every mode (unstable, decaying, secular): the tail's drift terms
SPECS["mixed6_drift"] = dict(SPECS["mixed6"], name="mixed6_drift",
                             c=[0.2, -0.1, 0.3, 0.5, -0.4, 0.25])
_CACHE = {}


def frame_search(name, kind):
    """(reference, params, row probe) of the scaled frame's search of a model (a bundled
    one by name, or one of SPECS), or None when the kind has no frame."""
    if (name, kind) in _CACHE:
        return _CACHE[name, kind]
    spec = parse_spec(dict(SPECS[name])) if name in SPECS else \
        load_spec(ROOT / "models" / f"{name}.toml")
    md = _Modal(spec)
    n = md.mdl.n
    A, BRB, c = (np.array(v, dtype=float).reshape(n, -1) for v in (md.mdl.A, md.mdl.BRB,
                                                                    md.mdl.c))
    rows = list(range(n)) if kind == "fixed" else list(md.mdl.perm[:md.mdl.n1])
    fr = walk_frame.frame(md.split, rows)
    if fr is None:
        _CACHE[name, kind] = None
        return None
    p = cwalk.parameters(md.split, A, BRB, c, kind, rows, fr)
    t = ca.MX.sym("t")
    row = ca.Function("row", [t], [walk_frame.row_function(md.split, fr, md.mdl.BRB)(
        *modal.blocks_mx(md.split, t, md.assemble))])
    f = lambda M: np.array(M, dtype=float)                    # noqa: E731
    ref = NumericModel(f(spec.A), f(spec.B), f(spec.c).reshape(-1), f(spec.R),
                       list(spec.sampled), list(spec.free))
    out = (ref, p, lambda tt: (np.asarray(row(tt), float).reshape(-1),))
    _CACHE[name, kind] = out
    return out


def random_pairs(ref, kind, count, rng):
    """(x0, target) in the nominal regime's scales (positions 10, rates 1)."""
    n = ref.n
    scale = np.ones(n)
    scale[ref.sampled] = 10.0
    x0 = rng.uniform(-1, 1, (count, n)) * scale
    x1 = rng.uniform(-1, 1, (count, n)) * scale
    return x0, (x1 if kind == "fixed" else x1[:, ref.sampled])


def flag_search_check(monkeypatch, flag, ref, p, row, kind, x0, tg, ratio):
    """The twin's search (kinorrt.steering.walk) with the bound switched by ``walk.<flag>``:
    the same minima with and without it, each certified and the reference's global minimum
    (dense grid), and with it fewer than ``ratio`` times the exact probes."""
    from kinorrt.steering import walk
    exact, tfs = {}, {}
    for on in (False, True):
        monkeypatch.setattr(walk, flag, on)
        exact[on], out = 0, []
        for i in range(len(x0)):
            st = {}
            tf, cert = walk.walk(row, x0[i], p, tg[i], st)
            assert cert
            exact[on] += st["exact"]
            out.append(tf)
        tfs[on] = np.array(out)
    np.testing.assert_allclose(tfs[True], tfs[False], rtol=1e-6)
    assert exact[True] < ratio * exact[False], exact
    for i in range(len(x0)):
        c = ref.costs_at(kind, x0[i:i + 1], tg[i:i + 1], tfs[True][i:i + 1])[0]
        grid = ref.search_grid(float(c) * 1.01)
        best = ref.costs(kind, x0[i:i + 1], tg[i:i + 1], grid).min(1)[0]
        assert c <= best * (1 + 1e-6) + 1e-12, (i, c, best)
