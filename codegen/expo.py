"""Stage 3 for models whose A is not nilpotent: CasADi functions over the modal evaluation.

Same function names and signatures as the nilpotent path (`kinorrt.codegen.emit`):
``<kind>_cost(x0, target, tf) -> (cost, running, penalty, lam, xf, dcost)``,
``<kind>_opt(x0, target) -> (tf, cost, running, penalty, lam, xf, dcost)``,
``traj(x0, lam, tf, s) -> (x, u)``. The blocks e^{At}, drift and Gramian come from
`kinorrt.codegen.modal` (modal split, unstable part in reversed time, PSD addition rule, tables);
the algebra is SX (Jacobi-scaled Cholesky, never a general inverse) and the table lookups
MX. The arrival-time search is `kinorrt.codegen.search`.

Small tf (t < t_s, `kinorrt.codegen.graded`): the costs (``<kind>_cost``, so cost_at and the
cost ``<kind>_opt`` returns) and traj_ends are evaluated in the controllability-graded
coordinates w = T^-1 x from plain tables (no reversed time: e^{2 mu t} <= e^4 there), selected
by a CasADi conditional (one branch runs); without unstable modes the graded tables serve the
whole range. The search's probes and table rows stay modal (see `_kind_functions`). Fixed:
dt_w = T^-1 x1 - Fw w0 - gw, k_w = Gw^-1 dt_w, lam = -2 T^-T k_w, and
dc/dt in w (lam_w^T BRB_w lam_w on the first level only). PFF: the free state x2 = P u in the
graded free basis (normal equations in u), and the cost and costate from the sampled
sub-Gramian in its graded basis, G' = P1 G_ss P1^T (its own series below H), so neither the
normal equations nor the residual cancel; dc/dt takes x_f in w from u (T^-1 x2 would cancel).
Accuracy: see `kinorrt.codegen.graded` (cost_at within 1e-8 of 60-digit mpmath from tf = 1e-6,
observed <= 1e-12).

Costs, in the scaled modal coordinates of `kinorrt.codegen.modal` (z = V^-1 x, D = diag(I, Du)):
  fixed:  dt = D z1 - F z0 - gs, k = Gs^-1 dt, c = t + dt^T k, costate
          lam = -2 V^-T D^T k (bounded: D^T decays on the unstable part);
  PFF:    z1 = V^-1 P^T [xc; x2] is affine in x2, dt = a + M x2; x2 minimises
          |L^-1 (a + M x2)|^2 + 1/2 x2^T S x2 (Gs = L L^T), normal equations of size n2.
dc/dt is Webb's formula (fixed) or H(tf) (PFF) from the costate, as in the nilpotent path.

traj: x(s) = V D(s)^-1 [F(s) z0 + gs(s) - 1/2 Gs(s) p], p = [Fs(tf-s)^T lz_s;
Du(tf)^-T lz_u], lz = V^T lam. It grows with the unstable modes like any forward
propagation of a costate: relative error about eps kappa(V) e^{2 mu tf} (mu the largest
unstable rate), so with unstable modes the runtime uses traj_ends instead.

traj_ends(x0, x1, tf, s) -> (x, u, mu) (models with unstable modes only): the edge from both
ends, nothing propagated in a growing direction. Its costate is recomputed from the end
states as the bounded pair p = -2 k (k as in the fixed cost at tf, z coordinates):
p_s = lambda_s(tf), p_u = lambda_u(0). With sigma = tf - s, the costate at s is
lambda(s) = [Fs(sigma)^T p_s; Du(s)^T p_u] (both factors decay), u = -1/2 R^-1 Bz^T lambda,
and the stable part runs forward from x0, the unstable part backward from x1:

    z_s(s) = Fs(s) z0_s + gs_s(s) - 1/2 [Gs(s) (Fs(sigma)^T p_s; p_u)]_s
    z_u(s) = Du(sigma) z1_u - gs_u(sigma) + 1/2 [Gs(sigma) (p_s; Du(s)^T p_u)]_u

(the variation-of-constants integrals of each part against the costate, in the tables'
bounded quantities: Gs_su(s) = Gz_su(s) Du(s)^T, Gs_uu(sigma) is the Gramian of -Au). At s =
tf it is x1 up to the Cholesky solve of k (z_u(tf) = z1_u exactly), at s = 0 it is x0; the
relative error is about eps kappa(V) cond(Gs) at any tf, not e^{2 mu tf}. For a PFF edge x1
is its full final state: the PFF optimum is the fixed-final-state optimum to that state.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from kinorrt.codegen import graded, modal, walk, walk_frame, walk_small
from kinorrt.codegen.emit import CostFunctions, Emitted, _Model
from kinorrt.codegen.spec import LinearModel
from kinorrt.errors import DerivationError


class _Modal:
    def __init__(self, model: LinearModel):
        self.mdl = _Model(model)
        A, BRB, c = (np.array(v, dtype=float) for v in (self.mdl.A, self.mdl.BRB, self.mdl.c))
        self.split = modal.build(A, BRB, c)
        self.assemble = modal.assemble_function(self.split)
        self.unstable = self.split.nu > 0
        # small tf: the controllability-graded plain tables (`kinorrt.codegen.graded`) for
        # t < t_s; the modal ones from t_s on (switch) when t_s is below their range
        self.graded = graded.build(A, np.array(self.mdl.B, dtype=float),
                                   np.array(self.mdl.model.R, dtype=float), c,
                                   self.split.t_max, self.mdl.perm[:self.mdl.n1],
                                   self.mdl.perm[self.mdl.n1:])
        self.assemble_g = modal.assemble_function(self.graded.split)
        self.switch = self.graded.t_s < self.split.t_max

    def block_symbols(self):
        n = self.split.n
        return (ca.SX.sym("Fx", n, n), ca.SX.sym("Dx", n, n), ca.SX.sym("Gx", n, n),
                ca.SX.sym("gx", n))

    def D(self, Dx, v):
        """Dx v (v itself without unstable modes: Dx = I exactly)."""
        return ca.mtimes(Dx, v) if self.unstable else v


def _symbols(kind, mdl):
    """The SX arguments (x0, target, tf) of one kind's cost."""
    return (ca.SX.sym("x0", mdl.n), ca.SX.sym("target", mdl.n if kind == "fixed" else mdl.n1),
            ca.SX.sym("tf"))


def _solve(L, s, b):
    """M^-1 b for M = S^-1 L L^T S^-1 (`modal.chol_scaled`)."""
    return modal.unwhiten(L, s, modal.whiten(L, s, b))


def _fixed_cost(t, L, s, dt):
    """The fixed final state's cost t + dt^T G^-1 dt and k = G^-1 dt, G = S^-1 L L^T S^-1."""
    y = modal.whiten(L, s, dt)
    return t + ca.dot(y, y), modal.unwhiten(L, s, y)


def _pff_cost(t, L, s, a, M, Sq):
    """PFF: u minimising (a + M u)^T G^-1 (a + M u) + 1/2 u^T Sq u (the whitened normal
    equations, their own Jacobi-scaled Cholesky), the running cost t + that residual's energy
    and k = G^-1 (a + M u): (u, running, k)."""
    at, Mt = modal.whiten(L, s, a), modal.whiten(L, s, M)
    N = ca.mtimes(Mt.T, Mt) + 0.5 * Sq
    LN, sN = modal.chol_scaled(N)
    u = _solve(LN, sN, -ca.mtimes(Mt.T, at))
    r = at + ca.mtimes(Mt, u)
    return u, t + ca.dot(r, r), modal.unwhiten(L, s, r)


def _pff_end(mdl, S, xt, x2, running):
    """PFF: (penalty 1/2 x2^T S x2, cost, final state) from the sampled target and x2."""
    penalty = 0.5 * ca.dot(x2, ca.mtimes(S, x2))
    xf = ca.vertcat(xt, x2)[list(np.argsort(mdl.perm))]
    return penalty, running + penalty, xf


def _kind_sx(kind, md: _Modal, S):
    """SX (x0, target, tf, Fx, Dx, Gx, gx) -> (cost, running, penalty, lam, xf, dcost), and
    the probe of the walk -> (cost, dcost, p0), computing only what it returns."""
    mdl = md.mdl
    n, n1 = mdl.n, mdl.n1
    x0, xt, t = _symbols(kind, mdl)
    Fx, Dx, Gx, gx = md.block_symbols()
    free_part = ca.mtimes(Fx, x0) + gx
    L, s = modal.chol_scaled(Gx)
    if kind == "fixed":
        cost, k = _fixed_cost(t, L, s, md.D(Dx, xt) - free_part)
        running, penalty, xf = cost, ca.SX(0), xt
    else:
        samp, free = mdl.perm[:n1], mdl.perm[n1:]
        Dfull = Dx if md.unstable else ca.SX.eye(n)
        x2, running, k = _pff_cost(t, L, s, ca.mtimes(Dfull[:, samp], xt) - free_part,
                                   Dfull[:, free], S)
        penalty, cost, xf = _pff_end(mdl, S, xt, x2, running)
    lam = -2 * (ca.mtimes(Dx.T, k) if md.unstable else k)
    dcost = 1 + ca.dot(lam, ca.mtimes(mdl.A, xf) + mdl.c) \
        - 0.25 * ca.dot(lam, ca.mtimes(mdl.BRB, lam))
    # the walk's anchor data (kinorrt.codegen.walk): the costate at the start of the edge,
    # p0 = e^{A^T t} d with d = -lam / 2 = Dx^T k; e^{A^T t} Dx^T = Fx^T (both bounded)
    p0 = ca.mtimes(Fx.T, k)
    if md.unstable and not walk.CERTIFY_UNSTABLE:
        # the adaptive walk's curvature estimate (kinorrt.codegen.walk, models with unstable
        # modes): c'' >= -1/2 (A^T d)^T G (A^T d) for the fixed final state, in the scaled
        # coordinates -1/2 (A^T k)^T Gx (A^T k)
        atk = ca.mtimes(mdl.A.T, k)
        p0 = 0.5 * ca.dot(atk, ca.mtimes(Gx, atk))
        probe_outs = (cost, dcost, p0)
    else:
        # second-order anchor data: the costate correction e (lam(s) = d + (s - b) e, free
        # components zero for PFF) maximising the dual's quadratic term, e = G^-1 w1 with
        # w1 = delta' - G' d = -Fx (A x0 + c + BRB p0); p1 = Fx^T e, gamma = w1^T e
        w1 = -ca.mtimes(Fx, ca.mtimes(mdl.A, x0) + mdl.c + ca.mtimes(mdl.BRB, p0))
        if kind == "fixed":
            # with unstable modes the same in the scaled frame: G^-1 w1 = Dx^T Gx^-1 Dx w1,
            # Dx e^{Ab} = Fx, so e^{A^T b} e = Fx^T Gx^-1 (Dx w1) and gamma = |L^-1 Dx w1|^2
            yw = modal.whiten(L, s, w1)
            ev = modal.unwhiten(L, s, yw)
        elif md.unstable:     # PFF with unstable modes: first-order data only (e = 0)
            yw, ev = ca.SX.zeros(1, 1), ca.SX.zeros(n, 1)
        elif S is None or not np.any(np.array(S)):
            samp = mdl.perm[:n1]
            Ls, ss = modal.chol_scaled(Gx[samp, samp])
            yw = modal.whiten(Ls, ss, w1[samp])
            es = modal.unwhiten(Ls, ss, yw)
            ev = ca.SX.zeros(n, 1)
            for i, j in enumerate(samp):
                ev[j] = es[i]
        else:                 # terminal penalty: first-order data only (e = 0)
            yw, ev = ca.SX.zeros(1, 1), ca.SX.zeros(n, 1)
        probe_outs = (cost, dcost, p0, ca.mtimes(Fx.T, ev), ca.dot(yw, yw))
    full = [cost, running, penalty, lam, xf, dcost]
    sx_full = ca.Function(f"{kind}_sx", [x0, xt, t, Fx, Dx, Gx, gx],
                          [ca.densify(ca.SX(o)) for o in full], {"cse": True})
    sx_probe = ca.Function(f"{kind}_probe_sx", [x0, xt, t, Fx, Dx, Gx, gx],
                           [ca.densify(ca.SX(o)) for o in probe_outs], {"cse": True})
    return sx_full, sx_probe


def _graded_sx(kind, md: _Modal, S):
    """The full cost function of `_kind_sx` over the graded plain blocks (Fw, Dw = I, Gw, gw) of
    `kinorrt.codegen.graded` (w = T^-1 x): the whitening, the costate and dc/dt in w, where
    every block of Gw is accurate relative to its own t^(p+q-1) size; dc/dt's
    lam^T BRB lam is |B_w^T lam_w|^2 on the first level (exactly structured BRB_w: in x the
    deep levels' t^-(2k-1) costate would cancel there)."""
    mdl, gd = md.mdl, md.graded
    n, n1 = mdl.n, mdl.n1
    Ti, Aw, BRBw, cw = (ca.DM(v) for v in (gd.Tinv, gd.Aw, gd.BRBw, gd.cw))
    x0, xt, t = _symbols(kind, mdl)
    Fw, Dw, Gw, gw = md.block_symbols()
    w0 = ca.mtimes(Ti, x0)
    free_part = ca.mtimes(Fw, w0) + gw
    L, s = modal.chol_scaled(Gw)
    if kind == "fixed":
        cost, k = _fixed_cost(t, L, s, ca.mtimes(Ti, xt) - free_part)
        running, penalty, xf = cost, ca.SX(0), xt
    else:
        samp = mdl.perm[:n1]
        # x2 = P u: in u the normal equations are graded (`kinorrt.codegen.graded.free_basis`)
        P = ca.DM(gd.P)
        uu, running, k = _pff_cost(t, L, s, ca.mtimes(Ti[:, samp], xt) - free_part,
                                   ca.DM(gd.MP), ca.mtimes([P.T, S, P]))
        x2 = ca.mtimes(P, uu)
        penalty, cost, xf = _pff_end(mdl, S, xt, x2, running)
        # in w from u, not T^-1 xf: x2 is large along the shallow levels (~t^-(kmax-1)),
        # its deep-level part small, and T^-1 x2 would cancel the one against the other
        xf_w = ca.mtimes(Ti[:, samp], xt) + ca.mtimes(ca.DM(gd.MP), uu)
        if S is None or not np.any(np.array(S)):
            # the cost and costate from the sampled sub-Gramian in its graded basis
            # (`kinorrt.codegen.graded`): r above is the small difference of large terms
            # when the sampled states carry shallow levels (the minimum ~t^-1 where the
            # whitened target is ~t^-3); Z = O Gw Ks^T by its own series below H
            Ks, O = ca.DM(gd.Ks), ca.DM(gd.O)
            Zs = ca.SX(ca.DM(gd.Zser[-1]))
            for cf in reversed(gd.Zser[:-1]):
                Zs = Zs * t + ca.DM(cf)
            Z = ca.if_else(t < gd.split.H, Zs, ca.mtimes([O, Gw, Ks.T]))
            Gp = (Z[:n1, :] + Z[:n1, :].T) / 2
            dp = ca.mtimes(ca.DM(gd.P1), xt) - ca.mtimes(Ks, free_part)
            Lp, sp_ = modal.chol_scaled(Gp)
            running, kp = _fixed_cost(t, Lp, sp_, dp)
            cost = running + penalty
            k = ca.mtimes(Ks.T, kp)        # G_w^-1 dt_w at the optimum: T^T E_s P1^T kp
    if kind == "fixed":
        xf_w = ca.mtimes(Ti, xf)
    lam_w = -2 * k
    lam = ca.mtimes(Ti.T, lam_w)
    dcost = 1 + ca.dot(lam_w, ca.mtimes(Aw, xf_w) + cw) \
        - 0.25 * ca.dot(lam_w, ca.mtimes(BRBw, lam_w))
    full = [cost, running, penalty, lam, xf, dcost]
    return ca.Function(f"{kind}_gsx", [x0, xt, t, Fw, Dw, Gw, gw],
                       [ca.densify(ca.SX(o)) for o in full], {"cse": True})


def _switched(name, md: _Modal, args, t, modal_fn, graded_fn):
    """MX outputs of graded_fn(args, graded blocks at t) for t < t_s, else of
    modal_fn(args, modal blocks at t) (a conditional: only one branch runs)."""
    g_outs = graded_fn(*args, *modal.blocks_mx(md.graded.split, t, md.assemble_g))
    if not md.switch:
        return list(g_outs)
    fg = ca.Function(f"{name}_graded", args, list(g_outs))
    fm = ca.Function(f"{name}_modal", args,
                     list(modal_fn(*args, *modal.blocks_mx(md.split, t, md.assemble))))
    sw = ca.Function.conditional(f"{name}_switch", [fg], fm)
    out = sw(t >= md.graded.t_s, *args)
    return [out] if isinstance(out, ca.MX) else list(out)


def _kind_functions(kind, md: _Modal, S, fr=None) -> CostFunctions:
    """MX (x0, target, tf) functions: full, cost only, and the probe of the tf search: (cost,
    dc/dt, ...), or with the scaled frame fr of a model with unstable modes the model-only
    row at tf (`kinorrt.codegen.walk_frame`)."""
    sx, sx_probe = _kind_sx(kind, md, S)
    gsx = _graded_sx(kind, md, S)
    mdl = md.mdl
    x0 = ca.MX.sym("x0", mdl.n)
    xt = ca.MX.sym("target", mdl.n if kind == "fixed" else mdl.n1)
    t = ca.MX.sym("tf")
    blocks = modal.blocks_mx(md.split, t, md.assemble)
    args = [x0, xt, t]
    outs = _switched(f"{kind}_cost", md, args, t, sx, gsx)
    full = ca.Function(f"{kind}_cost", args, list(outs), ["x0", "target", "tf"],
                       ["cost", "running", "penalty", "lam", "xf", "dcost"])
    # the search's probe stays on the modal blocks at every tf (the graded path serves the
    # costs, `traj_ends` and cost_at only): the scaled frame's row and the fixed-costate
    # probe hold W = Gs_r^-1 (or p0, p1) as dense values in the mixed x / frame coordinates,
    # where below t ~ 5e-3 on the cart-pole rounding W entrywise (eps |W|, cond ~ t^-6)
    # makes J = t + a^T W a garbage whatever Gramian W came from: with W from the graded
    # blocks the row gave J = -5.9e10 at tf = 1.42e-4 where the cost is +9.7e10 (pair 4332
    # of the cart-pole's fast pff sweep), an incumbent below every true cost, and the search
    # returned it. A probe's J must be a true cost (the incumbent): below t_s the search
    # takes J and dJ/dt from this <kind>_cost (`walk_small`, t_graded) and the bounds' other
    # data from the row; see `kinorrt.codegen.graded` ("The search").
    if fr is not None:
        # the row at tf (x0 and target unused: the probe's signature)
        row = walk_frame.row_function(md.split, fr, mdl.BRB)(*blocks)
        probe = ca.Function(f"{kind}_probe", args, [row], ["x0", "target", "tf"], ["row"])
    else:
        pouts = sx_probe(x0, xt, t, *blocks)
        probe = ca.Function(f"{kind}_probe", args, list(pouts), ["x0", "target", "tf"],
                            ["cost", "dcost", "curv"] if md.unstable
                            and not walk.CERTIFY_UNSTABLE else
                            ["cost", "dcost", "p0", "p1", "gamma"])
    return CostFunctions(full, ca.Function(f"{kind}_cost_only", args, [outs[0]]), probe)


def _traj_function(md: _Modal) -> ca.Function:
    mdl, sp = md.mdl, md.split
    x0, lam = ca.SX.sym("x0", mdl.n), ca.SX.sym("lam", mdl.n)
    bs, bq = md.block_symbols(), md.block_symbols()     # at s and at sigma = tf - s
    Fx_s, Dx_s, Gx_s, gx_s = bs
    Fx_q, Dx_q, _, _ = bq
    if md.unstable:
        # x(s) = Dx(s)^-1 [Fx(s) x0 + gx(s) - 1/2 Gx(s) Fx(sig)^T Dx(tf)^-T lam]
        p = ca.mtimes(Fx_q.T, ca.solve(ca.mtimes(Dx_s, Dx_q).T, lam))
        inner = ca.mtimes(Fx_s, x0) + gx_s - 0.5 * ca.mtimes(Gx_s, p)
        x = ca.solve(Dx_s, inner)
        back = ca.mtimes(Fx_q.T, ca.solve(Dx_q.T, lam))       # e^{A^T sig} lam
    else:
        back = ca.mtimes(Fx_q.T, lam)
        x = ca.mtimes(Fx_s, x0) + gx_s - 0.5 * ca.mtimes(Gx_s, back)
    u = -0.5 * ca.mtimes(mdl.RinvBT, back)
    inner_fn = ca.Function("traj_sx", [x0, lam, *bs, *bq], [ca.densify(x), ca.densify(u)],
                           {"cse": True})
    X0, LAM = ca.MX.sym("x0", mdl.n), ca.MX.sym("lam", mdl.n)
    TF, S = ca.MX.sym("tf"), ca.MX.sym("s")
    out = inner_fn(X0, LAM, *modal.blocks_mx(sp, S, md.assemble),
                   *modal.blocks_mx(sp, TF - S, md.assemble))
    return ca.Function("traj", [X0, LAM, TF, S], list(out), ["x0", "lam", "tf", "s"],
                       ["x", "u"])


def _traj_ends_function(md: _Modal) -> ca.Function:
    """traj_ends (see the module docstring): SX algebra over the blocks at tf, s, tf - s."""
    mdl, sp = md.mdl, md.split
    n, ns = sp.n, sp.ns
    V, Vi = ca.DM(sp.V), ca.DM(sp.Vinv)
    x0, x1, t = ca.SX.sym("x0", n), ca.SX.sym("x1", n), ca.SX.sym("tf")
    bt, bs, bq = md.block_symbols(), md.block_symbols(), md.block_symbols()
    Fx_t, Dx_t, Gx_t, gx_t = bt
    L, sc = modal.chol_scaled(Gx_t)
    kx_modal = ca.Function("traj_ends_k", [x0, x1, t, *bt], [_solve(
        L, sc, ca.mtimes(Dx_t, x1) - ca.mtimes(Fx_t, x0) - gx_t)])
    kx = ca.SX.sym("k", n)
    p = -2 * ca.mtimes(V.T, kx)                       # z coordinates: -2 k_z = -2 V^T k_x
    ps, pu = p[:ns], p[ns:]

    def z_blocks(b):
        Fx, Dx, Gx, gx = b
        return (ca.mtimes([Vi, Fx, V]), ca.mtimes([Vi, Dx, V]), ca.mtimes([Vi, Gx, Vi.T]),
                ca.mtimes(Vi, gx))
    F_s, D_s, G_s, g_s = z_blocks(bs)                   # at s
    F_q, D_q, G_q, g_q = z_blocks(bq)                   # at sigma = tf - s
    z0, z1 = ca.mtimes(Vi, x0), ca.mtimes(Vi, x1)
    lam_s = ca.mtimes(F_q[:ns, :ns].T, ps)              # costate at s, stable part
    lam_u = ca.mtimes(D_s[ns:, ns:].T, pu)              # and unstable part
    zs = ca.mtimes(F_s[:ns, :ns], z0[:ns]) + g_s[:ns] \
        - 0.5 * ca.mtimes(G_s[:ns, :], ca.vertcat(lam_s, pu))
    zu = ca.mtimes(D_q[ns:, ns:], z1[ns:]) - g_q[ns:] \
        + 0.5 * ca.mtimes(G_q[ns:, :], ca.vertcat(ps, lam_u))
    x = ca.mtimes(V, ca.vertcat(zs, zu))
    mu = ca.mtimes(Vi.T, ca.vertcat(lam_s, lam_u))     # x-coordinate costate at s
    u = -0.5 * ca.mtimes(mdl.RinvBT, mu)
    inner = ca.Function("traj_ends_sx", [x0, x1, kx, *bs, *bq],
                        [ca.densify(x), ca.densify(u), ca.densify(mu)], {"cse": True})
    X0, X1, TF, S = ca.MX.sym("x0", n), ca.MX.sym("x1", n), ca.MX.sym("tf"), ca.MX.sym("s")
    k_mx = kx_modal(X0, X1, TF, *modal.blocks_mx(sp, TF, md.assemble))
    out = inner(X0, X1, k_mx, *modal.blocks_mx(sp, S, md.assemble),
                *modal.blocks_mx(sp, TF - S, md.assemble))
    if md.switch:
        # below t_s the plain edge in the graded coordinates (`_traj_ends_graded`)
        fg = ca.Function("traj_ends_graded", [X0, X1, TF, S], list(_traj_ends_graded(md)(
            X0, X1, TF, *modal.blocks_mx(md.graded.split, TF, md.assemble_g),
            *modal.blocks_mx(md.graded.split, S, md.assemble_g),
            *modal.blocks_mx(md.graded.split, TF - S, md.assemble_g))))
        fm = ca.Function("traj_ends_modal", [X0, X1, TF, S], list(out))
        out = ca.Function.conditional("traj_ends_switch", [fg], fm)(TF >= md.graded.t_s,
                                                                     X0, X1, TF, S)
    return ca.Function("traj_ends", [X0, X1, TF, S], list(out), ["x0", "x1", "tf", "s"],
                       ["x", "u", "mu"])


def _traj_ends_graded(md: _Modal) -> ca.Function:
    """traj_ends for tf < t_s (nothing has grown: e^{2 mu tf} <= e^4): the plain edge in
    w = T^-1 x (`kinorrt.codegen.graded`), w(s) = Fw(s) w0 + gw(s) + Gw(s) Fw(sigma)^T kw,
    kw = Gw(tf)^-1 (w1 - Fw(tf) w0 - gw(tf)), costate lam_w(s) = -2 Fw(sigma)^T kw,
    u = -1/2 R^-1 B_w^T lam_w. Every product is of blocks accurate to their own t^(p+q-1)
    size, so the states keep eps relative to the edge's largest (the x-coordinate products
    of the modal path lose eps (|A| t)^-(kmax-1): 0.3 at tf = 1e-5 on the cart-pole)."""
    gd, mdl, n = md.graded, md.mdl, md.mdl.n
    Ti, T = ca.DM(gd.Tinv), ca.DM(gd.T)
    RinvBwT = ca.DM(np.linalg.solve(np.asarray(mdl.model.R, dtype=float), gd.Bw.T))
    x0, x1, t = ca.SX.sym("x0", n), ca.SX.sym("x1", n), ca.SX.sym("tf")
    bt, bs, bq = md.block_symbols(), md.block_symbols(), md.block_symbols()
    w0 = ca.mtimes(Ti, x0)
    L, sc = modal.chol_scaled(bt[2])
    kw = _solve(L, sc, ca.mtimes(Ti, x1) - ca.mtimes(bt[0], w0) - bt[3])
    v = ca.mtimes(bq[0].T, kw)
    w = ca.mtimes(bs[0], w0) + bs[3] + ca.mtimes(bs[2], v)
    lam_w = -2 * v
    return ca.Function("traj_ends_gsx", [x0, x1, t, *bt, *bs, *bq],
                       [ca.densify(ca.mtimes(T, w)), ca.densify(-0.5 * ca.mtimes(RinvBwT, lam_w)),
                        ca.densify(ca.mtimes(Ti.T, lam_w))], {"cse": True})


CHECK_POINTS = 5      # identity checks at this many times, geometric over the model's range
CHECK_STEP = 1e-3     # relative step of the Richardson difference


def check_times(A: np.ndarray, mu: float) -> np.ndarray:
    """From 0.3 / max(1, |A|_1) to max(10 / max(1, |A|_1), 20 / mu) (mu: the largest unstable
    rate, 0 without unstable modes; 2 mu t = 40 there: e^{40} growth that only the modal
    split keeps bounded)."""
    scale = 1.0 / max(1.0, float(np.abs(A).sum(0).max()))
    hi = max(10.0 * scale, 20.0 / mu if mu > 0 else 0.0)
    return np.geomspace(0.3 * scale, hi, CHECK_POINTS)


def _scaled_cond(G: np.ndarray) -> float:
    """The Jacobi-scaled condition number of a Gramian (inf when a diagonal entry is 0)."""
    d = np.sqrt(np.abs(np.diag(G)))
    return float("inf") if (d == 0).any() else float(np.linalg.cond(G / d[:, None] / d[None, :]))


def _richardson(f, t, h):
    """f'(t) by the 4-point central rule (error O(h^4))."""
    return (8 * (f(t + h) - f(t - h)) - (f(t + 2 * h) - f(t - 2 * h))) / (12 * h)


def identity_checks(md: _Modal, fns: dict) -> None:
    """Generation-time identities of the emitted functions (DerivationError when one fails):
    dc/dt of every kind (Webb's formula / H(tf), from the costate) equals the derivative of
    its cost (4-point Richardson difference), and traj_ends reproduces both end states, at
    seeded pairs and the times of `check_times`. Tolerances from the conditioning: the
    costs' relative rounding is at most eps_c = (LEVELS + 2) n eps kappa(V) cond(Gs), cond(Gs)
    the Jacobi-scaled condition number at that time (modal.py's accuracy bound) of the modal
    Gramian or of its image V Gs V^T in the state coordinates, whichever is larger (the modal
    one can be diagonal, cond 1, while the states mix its graded entries: a pendulum's
    traj_ends missed its end states by 1.6e-13, 250 eps, at cond(Gs) = 1), so the
    difference may err by eps_c |c| / h (+ its truncation, estimated at 2h), the derivative by
    eps_c (1 + |c'|) more, and
    traj_ends by eps_c max(|x0|, |x1|, |free motion|) (with a factor 10, traj_ends 50)."""
    sp, n = md.split, md.split.n
    rng = np.random.default_rng(20261217)
    A = np.array(md.mdl.A, dtype=float)
    mu = float(np.max(np.linalg.eigvals(A).real)) if md.unstable else 0.0
    times = check_times(A, mu)
    tt = ca.MX.sym("t")
    t_blocks = ca.Function("check_blocks", [tt], modal.blocks_mx(sp, tt, md.assemble))
    eps = np.finfo(float).eps
    for kind, _ in md.mdl.kinds():
        full = fns[f"{kind}_cost"]
        for t in times.tolist():
            G = np.array(t_blocks(t)[2], dtype=float)
            cond = max(_scaled_cond(G), _scaled_cond(sp.V @ G @ sp.V.T))
            eps_c = (modal.LEVELS + 2) * n * eps * sp.kappa_v * cond
            x0 = rng.standard_normal(n)
            xt = rng.standard_normal(n if kind == "fixed" else len(md.mdl.perm[:md.mdl.n1]))
            cost = lambda tau: float(full(x0, xt, tau)[0])      # noqa: E731
            h = CHECK_STEP * t
            fd, fd2 = (_richardson(cost, t, h * k) for k in (1, 2))
            out = full(x0, xt, t)
            c, dc = float(out[0]), float(out[5])
            # rounding (conditioning) + truncation (estimated by the same rule at 2h: its
            # error is 16 times the one at h)
            tol = 10 * eps_c * (abs(c) / h + 1 + abs(dc)) + 2 * abs(fd2 - fd) \
                + 1e-12 * (1 + abs(dc))
            if not abs(dc - fd) <= tol:
                raise DerivationError(f"{kind}: the dc/dt identity failed at t = {t:.3g}: "
                                      f"closed form {dc:.10g}, derivative of the cost "
                                      f"{fd:.10g} (tolerance {tol:.3g} from kappa(V) = "
                                      f"{sp.kappa_v:.3g}, cond(Gs) = {cond:.3g})")
            if kind == "fixed" and "traj_ends" in fns:
                ts = np.array([0.0, t])
                X = np.array(fns["traj_ends"].map(2)(np.tile(x0[:, None], 2),
                                                     np.tile(xt[:, None], 2), t, ts.reshape(1, 2))[0])
                err = max(np.abs(X[:, 0] - x0).max(), np.abs(X[:, 1] - xt).max())
                # the states, and the free motion (a drift c of 1e9 moves it far from both)
                size = max(np.abs(x0).max(), np.abs(xt).max(),
                           float(np.abs(np.array(t_blocks(t)[3], dtype=float)).max()),
                           float(np.abs(np.array(t_blocks(t)[0], dtype=float) @ x0).max()))
                # factor 50, not 10: the end states combine the tables at s and tf - s
                # and a Cholesky solve, each within eps_c (an unstable model with B = 1e-21
                # missed by 1.35e-13 = 1.2 x 10 eps_c at t = 162 by rounding alone)
                if not err <= 50 * eps_c * (1 + size):
                    raise DerivationError(f"traj_ends: misses the end states by {err:.3g} at "
                                          f"t = {t:.3g} (cond(Gs) = {cond:.3g})")


def emit_modal(model: LinearModel) -> Emitted:
    """All functions of a model whose A is not nilpotent."""
    md = _Modal(model)
    fns, degrees = {}, {}
    mats = [np.array(v, dtype=float).reshape(md.mdl.n, -1)
            for v in (md.mdl.A, md.mdl.BRB, md.mdl.c)]
    searches = {}
    for kind, S in md.mdl.kinds():
        # the table probe's rows: all for the fixed final state, the sampled ones for PFF
        # (none with a terminal penalty: its probe carries first-order data only); with
        # unstable modes the scaled frame of those rows (`kinorrt.codegen.walk_frame`; none
        # when they do not see every unstable mode)
        if kind == "fixed":
            rows = list(range(md.mdl.n))
        elif S is None or not np.any(np.array(S)):
            rows = list(md.mdl.perm[:md.mdl.n1])
        else:
            rows = None
        fr = None
        if md.unstable:
            if walk.SCALED_FRAME and rows is not None:
                fr = walk_frame.frame(md.split, rows)
            if fr is None:
                rows = None       # (the plain table probe is written for D = I)
        cfs = _kind_functions(kind, md, S, fr)
        fns[f"{kind}_cost"] = cfs.full
        fns[f"{kind}_probe"] = cfs.value
        searches[kind] = walk_small.parameters(walk.parameters(md.split, *mats, kind, rows, fr),
                                               md.graded.t_s if md.switch else None)
        if fr is not None:    # the scaled frame's anchor and prescan probe (its C calls them)
            fns.update(walk.frame_functions(searches[kind], kind))
        degrees[kind] = 0
    fns["traj"] = _traj_function(md)
    if md.unstable:
        fns["traj_ends"] = _traj_ends_function(md)
    identity_checks(md, fns)
    rate = float(max(0.0, np.max(np.linalg.eigvals(np.array(md.mdl.A, dtype=float)).real)))
    return Emitted(functions=fns, degrees=degrees, poly_degrees=(), searches=searches,
                   unstable_rate=rate if md.unstable else 0.0)
