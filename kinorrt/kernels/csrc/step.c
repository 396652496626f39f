#include "kernels.h"

/* ---------------------------------------------------------------- kino-informed's step */
/* The converging planner's ChooseParent and Rewire with branch and bound, each in one call
 * over the tree's own arrays (kinorrt/planners/fused.py): the grid query, the gathering of
 * the candidates' states and costs, and kr_choose / kr_rewire, where Python made a grid
 * call, fancy-indexed the rows and made a kernel call (same answers, same counts). */

/* No node within the radius of q: when the nearest node (its sampled part: the components
 * sel of its state) lies within step of q, Shrink leaves q as it is and the nearest is the
 * one candidate: branch and bound (its cost + lb_go against the limit: STEP_DOOMED) and
 * kr_choose of that candidate (STEP_CHOSEN, in gp->out[0], or STEP_NONE); info as
 * kr_step_choose's with m = h = 1. Otherwise (step <= 0, or a distance too close to step
 * to compare as numpy would) STEP_EMPTY: the caller's Nearest and Shrink. */
static long long step_nearest(const GridParams *gp, const ChooseParams *cp,
                              const double *states, const double *cost, long long chunk,
                              double safety, const long long *sel, double step, double *out,
                              long long *counts, long long *info) {
    long long a, near, j;
    double d2, s = 0.0, dist;
    if (!(step > 0.0) || gp->nout < 1) return STEP_EMPTY;
    near = kr_grid_nearest(gp, &d2);
    if (near < 0) return STEP_EMPTY;
    const double *x = states + near * cp->n;
    for (a = 0; a < gp->dim; a++) {
        double t = gp->q[a] - x[sel[a]];
        s += t * t;
    }
    dist = sqrt(s);
    if (!(dist < step * (1.0 - 1e-9))) return STEP_EMPTY;
    gp->out[0] = near;
    gp->pos[0] = 0;                     /* the kept one, for the caller's callbacks */
    info[0] = 1;
    if (!(gp->sa[near] + gp->sb[near] < gp->limit)) return STEP_DOOMED;
    info[1] = 1;
    j = kr_choose(cp, 1, x, gp->q, cost + near, chunk, safety, out, counts);
    if (j == -2) return -2;
    if (j < 0) return STEP_NONE;
    info[2] = 0;
    return STEP_CHOSEN;
}

/* Near(q) by the grid with the scores sa = cost, sb = lb_go and limit = c* (gp, set by
 * GridIndex.scored_query), then kr_choose over the candidates branch and bound keeps
 * (cost + lb_go < c*), in ascending id, targeting q. states (., n) and cost: the tree's.
 * info[0] = the number m of near ids (in gp->out, ascending when any is kept), info[1] =
 * the number h kept (positions in gp->pos), info[2] = the position in out of the chosen
 * parent (edge and total in out as kr_choose's). Returns STEP_ROOM (out too short: grow
 * it, ask again), STEP_EMPTY (m = 0), STEP_DOOMED (h = 0), STEP_SMALL (h <= small: the
 * caller's untested batch), STEP_NONE (no valid edge), STEP_CHOSEN, or -2 (a failure). */
long long kr_step_choose(const GridParams *gp, const ChooseParams *cp, const double *states,
                         const double *cost, long long small, long long chunk, double safety,
                         const long long *sel, double step, double *out, long long *counts,
                         long long *info) {
    long long m = kr_grid_within(gp), h, i, j, n = cp->n;
    info[0] = m;
    info[1] = 0;
    info[2] = -1;
    if (m < 0 || m > gp->nout) return STEP_ROOM;
    if (m == 0) return step_nearest(gp, cp, states, cost, chunk, safety, sel, step, out,
                                    counts, info);
    h = *gp->hope;
    info[1] = h;
    if (h == 0) return STEP_DOOMED;
    if (h <= small) return STEP_SMALL;
    double *x0 = malloc(sizeof(double) * (size_t)(h * n + h));
    if (!x0) return -2;
    double *c0 = x0 + h * n;
    for (i = 0; i < h; i++) {
        long long id = gp->out[gp->pos[i]];
        memcpy(x0 + i * n, states + id * n, sizeof(double) * (size_t)n);
        c0[i] = cost[id];
    }
    j = kr_choose(cp, h, x0, gp->q, c0, chunk, safety, out, counts);
    free(x0);
    if (j == -2) return -2;
    if (j < 0) return STEP_NONE;
    info[2] = gp->pos[j];
    return STEP_CHOSEN;
}

/* kr_step_choose over the informed samples Z[k] (k = next, next + 1, ... < end; rows of
 * gp->dim) as InformedSpace takes them: a sample with lb[k] >= best is rejected (no
 * iteration), the others are iterations; those that end DOOMED or NONE add no node and
 * change nothing the next one reads, so the run goes on, for at most `limit` iterations.
 * gp->q is left at the last sample queried. info[0..2] as kr_step_choose's for the sample
 * that ended the run; info[3] = its index k (or, for STEP_SCANNED, the next untaken one),
 * info[4] = iterations run (that one included; STEP_ROOM: not), info[5] = samples
 * rejected, info[6] = iterations that ended DOOMED or NONE, info[7] = their branch-and-bound
 * cuts (m, or m - h), info[8] = those that ended NONE. Returns kr_step_choose's outcome
 * for that sample, or STEP_SCANNED (the samples or the limit ran out), or -2. With gw
 * (not NULL), a STEP_CHOSEN sample k whose Rewire rows fit in gw->cap is grown at once:
 * kr_step_grow with gw's arguments and lb_go gw->gobuf[k] (its result in gw->m, its info
 * in gw->info), STEP_GROWN. */
long long kr_step_run(GridParams *gp, const ChooseParams *cp, const double *states,
                      const double *cost, long long small, long long chunk, double safety,
                      const long long *sel, double step, double *out, long long *counts,
                      const double *Z, const double *lb, long long next, long long end,
                      double best, long long limit, long long *info, GrowParams *gw) {
    long long k, it = 0, rej = 0, idle = 0, cut = 0, none = 0, code = STEP_SCANNED;
    for (k = next; k < end && it < limit; k++) {
        if (!(lb[k] < best)) { rej++; continue; }
        gp->q = Z + k * gp->dim;
        it++;
        code = kr_step_choose(gp, cp, states, cost, small, chunk, safety, sel, step, out,
                              counts, info);
        if (code == STEP_DOOMED) { idle++; cut += info[0]; code = STEP_SCANNED; continue; }
        if (code == STEP_NONE) {
            idle++;
            none++;
            cut += info[0] - info[1];
            code = STEP_SCANNED;
            continue;
        }
        if (code == STEP_ROOM) it--;
        break;
    }
    info[3] = k;
    info[4] = it;
    info[5] = rej;
    info[6] = idle;
    info[7] = cut;
    info[8] = none;
    if (code == STEP_CHOSEN && gw != NULL && info[0] + 1 <= gw->cap) {
        gw->m = kr_step_grow(gw->tp, gp, gw->cp, gw->gl, out, gw->i, info[2], gw->kind,
                             gw->gobuf[k], gw->go, gw->insert, info[0], best, gw->small,
                             gw->safety, gw->sel, gw->res, gw->cap, gw->counts, gw->info);
        return STEP_GROWN;
    }
    return code;
}

/* Rewire of the new node i (state states[i], cost ci, its parent at position j of ids)
 * over the K near nodes ids, with branch and bound: node k enters kr_rewire with the cost
 * min(cost[id], best - go[id]) (numpy's minimum: NaN if either is), so that it is steered
 * only if the edge can make it both cheaper and promising (BoundedRewire). info[0] = the
 * candidates that bound cuts (cap <= ci, the parent aside), info[1] = the batch's rows
 * with a NaN cost. The rest as kr_rewire: the ids of the selected nodes in sel (ascending
 * position), the batch in res (goal row last when goal is not NULL). Returns their number,
 * or -2. */
long long kr_step_rewire(const ChooseParams *cp, long long K, const long long *ids,
                         const double *states, const double *cost, const double *go,
                         double best, long long i, double ci, long long j, long long small,
                         double safety, const double *goal, long long *sel, double *res,
                         long long cap, long long *counts, long long *info) {
    long long n = cp->n, k, above = 0, r, q;
    double *x0 = malloc(sizeof(double) * (size_t)(K * n + K + 1));
    if (!x0) return -2;
    double *c0 = x0 + K * n;
    for (k = 0; k < K; k++) {
        long long id = ids[k];
        double b = best - go[id], c = cost[id];
        memcpy(x0 + k * n, states + id * n, sizeof(double) * (size_t)n);
        above += b > ci;
        if (k == j && !(b > ci)) above += 1;          /* the parent is not counted cut */
        c0[k] = (b != b || c != c) ? NAN : (c < b ? c : b);
    }
    info[0] = K - above;
    info[1] = 0;
    r = kr_rewire(cp, K, x0, states + i * n, c0, ci, j, small, safety, goal, sel, res, cap,
                  counts);
    free(x0);
    if (r < 0) return r;
    {
        const double *cst = res + cap * cp->widths[0];     /* the cost output */
        for (q = 0; q < r + (goal != NULL); q++) info[1] += cst[q] != cst[q];
    }
    for (k = 0; k < r; k++) sel[k] = ids[sel[k]];
    return r;
}

/* GoalEdges.in_region of x (n,) without a ball: |x - state| <= tol componentwise */
static int goal_in_region(const GoalParams *gl, const double *x, long long n) {
    long long a;
    for (a = 0; a < n; a++)
        if (!(fabs(x[a] - gl->state[a]) <= gl->tol[a])) return 0;
    return 1;
}

/* The node that kr_step_choose / kr_step_run chose, added, Rewired and connected to the
 * goal: node i (= the tree's n, with room for it) gets the edge `edge` (as kr_choose's
 * out: tf, cost, running, penalty, lam, xf) from its parent gp->out[j] (the near ids of the
 * last query, K of them), as Tree.add: state xf, cost cost[parent] + running, depth, the
 * parent's child list; its sampled part, the query point gp->q (Shrink left the sample as
 * it is), becomes point i of the grid (room for it; with `insert`, in its cell's list,
 * else the caller rebuilds the grid), and go[i] = go_i (NodeBounds). Then kr_step_rewire
 * of node i over those K near ids, with the fixed goal row when the node lies outside the
 * goal region (GoalEdges.needs_edge), and, with gl->connect, the node's goal edge (row i
 * of gl's arrays, room for it) as Connect sets it in FIXED mode: GoalEdges.set of the goal
 * row (GoalEdges.pick of the fixed batch), or set_reached. Returns kr_step_rewire's count of selected nodes
 * (their ids in sel, the batch in res, goal row last; info[2] = 1 when the goal row is
 * there), or -2. */
long long kr_step_grow(const TreeParams *tp, GridParams *gp, const ChooseParams *cp,
                       const GoalParams *gl, const double *edge, long long i, long long j,
                       long long kind, double go_i, double *go, long long insert, long long K,
                       double best, long long small, double safety, long long *sel,
                       double *res, long long cap, long long *counts, long long *info) {
    long long n = tp->dim, a, p = gp->out[j], f, r, needs;
    memcpy(tp->states + i * n, edge + 4 + n, sizeof(double) * (size_t)n);
    memcpy(tp->lam + i * n, edge + 4, sizeof(double) * (size_t)n);
    tp->parent[i] = p;
    tp->edge_cost[i] = edge[2];
    tp->cost[i] = tp->cost[p] + edge[2];
    tp->tf[i] = edge[0];
    tp->kind[i] = (signed char)kind;
    tp->penalty[i] = edge[3];
    tp->optimal[i] = 1;
    tp->depth[i] = tp->depth[p] + 1;
    f = tp->first_child[p];                     /* Tree._attach */
    tp->next_sibling[i] = f;
    tp->prev_sibling[i] = -1;
    if (f >= 0) tp->prev_sibling[f] = i;
    tp->first_child[p] = i;
    for (a = 0; a < gp->dim; a++) ((double *)gp->X)[a * gp->cap + i] = gp->q[a];
    if (insert) kr_grid_insert(gp, i, i + 1);
    go[i] = go_i;
    const double *x = tp->states + i * n;
    needs = gl->region == 0 || (gl->region == 1 && !goal_in_region(gl, x, n));
    info[2] = needs;
    r = kr_step_rewire(cp, K, gp->out, tp->states, tp->cost, go, best, i, tp->cost[i], j,
                       small, safety, needs ? gl->state : NULL, sel, res, cap, counts, info);
    if (r < 0 || !gl->connect) return r;
    if (!needs) {                               /* GoalEdges.set_reached */
        gl->cost[i] = 0.0;
        gl->pen[i] = 0.0;
        gl->tf[i] = 0.0;
        gl->kind[i] = (signed char)gl->no_edge;
        gl->status[i] = (signed char)gl->valid;
        gl->opt[i] = 1;
        return r;
    }
    {                                           /* the goal row r of the batch */
        long long o = 0, w;
        double g[6];
        for (w = 0; w < 4; w++) {               /* tf, cost, running, penalty */
            g[w] = res[o + r];
            o += cap * cp->widths[w];
        }
        if (!isfinite(g[2]) || !(g[0] > 0.0)) {
            gl->cost[i] = INFINITY;
            gl->status[i] = (signed char)gl->invalid;
            return r;
        }
        gl->cost[i] = g[2];
        gl->pen[i] = 0.0;
        gl->tf[i] = g[0];
        memcpy(gl->lam + i * n, res + o + r * n, sizeof(double) * (size_t)n);
        memcpy(gl->xf + i * n, gl->state, sizeof(double) * (size_t)n);
        gl->kind[i] = (signed char)gl->fixed_code;
        gl->status[i] = (signed char)gl->unknown;
        gl->opt[i] = 1;
    }
    return r;
}
