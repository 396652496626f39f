"""linear_speed_bound: a proven bound of |x'| between samples of an optimal linear edge."""
import numpy as np

import kinorrt
from kinorrt.world.linear import linear_speed_bound
from regimes import pairs


def test_bound_holds_on_a_fine_grid():
    for name in ("spring_mass_2d", "cartpole_upright", "clohessy_wiltshire"):
        model = kinorrt.load_model(name)
        BRB = model.B @ np.linalg.solve(model.R, model.B.T)
        rng = np.random.default_rng(2)
        x0, tg = pairs(model, "fixed", "nearby", 4, rng)
        b = model.steer("fixed", x0 * 0.2, tg * 0.2)
        for i in range(4):
            tf = float(b.tf[i])
            t = np.linspace(0, tf, 21)
            x, _ = model.trajectory(x0[i] * 0.2, b.lam[i], tf, t)
            if not np.isfinite(x).all():
                continue                 # refused by the model (unstable growth)
            bound = linear_speed_bound(model.A, BRB, model.c, t, x, b.lam[i], tf)
            fine = np.linspace(0, tf, 2001)
            xf, uf = model.trajectory(x0[i] * 0.2, b.lam[i], tf, fine)
            speed = np.linalg.norm(xf @ model.A.T + uf @ model.B.T + model.c, axis=1)
            assert speed.max() <= bound
            pos = model.sampled
            pb = linear_speed_bound(model.A, BRB, model.c, t, x, b.lam[i], tf, pos)
            ps = np.linalg.norm((xf @ model.A.T + uf @ model.B.T + model.c)[:, pos], axis=1)
            # within half a step of a sample the position speed stays below the bound
            near = np.abs(fine[:, None] - t[None]).min(1) <= (t[1] - t[0]) / 2 + 1e-12
            assert ps[near].max() <= pb
            assert bound <= 3 * speed.max() + 1.0      # and not vacuous
