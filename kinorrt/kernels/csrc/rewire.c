#include "kernels.h"

/* ---------------------------------------------------------------- Rewire candidates */
/* The rows k of x0 (K, n) with c0[k] > ci and k != j (nodes dearer than the new node);
 * when more than `small` remain, only those whose edge from `start` the exact test lets
 * cost less than c0[k] - ci. Their indices (ascending) go to sel; returns the count (-2
 * when out of memory) and adds the exact test's prunes to *pruned. */
static long long kr_rewire_select(const ExactParams *ex, long long K, const double *x0,
                           const double *start, const double *c0, double ci, long long j,
                           long long small, double safety, long long *sel, long long *pruned) {
    long long n = ex->n, m = 0, k, kept = 0, N1 = ex->N + 1;
    for (k = 0; k < K; k++)
        if (c0[k] > ci && k != j) sel[m++] = k;
    if (m <= small) return m;
    double *tg = malloc(sizeof(double) * (size_t)(m * n + m * N1 + m));
    unsigned char *keep = malloc((size_t)m);
    if (!tg || !keep) {
        free(tg);
        free(keep);
        return -2;
    }
    double *h = tg + m * n, *slack = h + m * N1;
    for (k = 0; k < m; k++) {
        memcpy(tg + k * n, x0 + sel[k] * n, sizeof(double) * (size_t)n);
        slack[k] = c0[sel[k]] - ci;
    }
    if (kr_exact_h(ex, m, start, 0, tg, n, h)) {
        free(tg);
        free(keep);
        return -2;
    }
    kr_exact_keep(ex, m, h, m, NULL, slack, safety, keep);
    for (k = 0; k < m; k++) if (keep[k]) sel[kept++] = sel[k];
    *pruned += m - kept;
    free(tg);
    free(keep);
    return kept;
}

/* One fixed-steering batch (cp->steer) from start to the rows sel[0..m) of x0 and, when
 * goal is not NULL, to the goal (the last row), at the arrival times tf when cp->at. Output
 * o of row q goes to res[off_o + q * widths[o]], off_o = cap * (widths[0] + ... +
 * widths[o-1]). Returns m, or -2 if the steering failed. */
static long long rewire_batch(const ChooseParams *cp, const double *x0, const double *start,
                              const long long *sel, long long m, const double *goal,
                              const double *tf, double *res, long long cap,
                              long long *counts) {
    long long n = cp->n, rows = m + (goal != NULL), k, o, off = 0;
    if (!rows) return 0;
    double *xin = malloc(sizeof(double) * (size_t)(2 * rows * n));
    if (!xin) return -2;
    double *tin = xin + rows * n, *outs[NOUT_MAX];
    const double *in[3] = {xin, tin, tf};
    for (k = 0; k < rows; k++) {
        memcpy(xin + k * n, start, sizeof(double) * (size_t)n);
        memcpy(tin + k * n, k < m ? x0 + sel[k] * n : goal, sizeof(double) * (size_t)n);
    }
    for (o = 0; o < cp->nout && o < NOUT_MAX; o++) {
        outs[o] = res + off;
        off += cap * cp->widths[o];
    }
    counts[C_STEER] += 1;
    counts[C_CAND] += rows;
    k = cp->steer(rows, in, outs);
    free(xin);
    return k ? -2 : m;
}

/* Rewire of a new node in one call: the candidates of kr_rewire_select (cp->ex is the
 * fixed-steering ExactParams), then their rewire_batch (fixed_opt) with the goal row last
 * when goal is not NULL, for cap >= K + 1 rows. Returns the number of candidates (their
 * indices in sel), or -2. counts: as kr_choose's. */
long long kr_rewire(const ChooseParams *cp, long long K, const double *x0, const double *start,
                    const double *c0, double ci, long long j, long long small, double safety,
                    const double *goal, long long *sel, double *res, long long cap,
                    long long *counts) {
    long long m = kr_rewire_select(cp->ex, K, x0, start, c0, ci, j, small, safety, sel,
                                   counts + C_PRUNED);
    return m < 0 ? m : rewire_batch(cp, x0, start, sel, m, goal, NULL, res, cap, counts);
}

/* Rewire of the delayed variants: the rows k of x0 (K, n) with c0[k] > ci and k != j,
 * steered from start at the arrival times max(dist[k] / speed, min_tf) (cp->steer is
 * fixed_cost), and the goal (last row, when goal is not NULL) at max(goal_dist / speed,
 * min_tf). Output o of row q to res[off_o + q * widths[o]] as kr_rewire, the arrival times
 * to tf_out. Returns the number of candidates (indices in sel), or -2. */
long long kr_rewire_at(const ChooseParams *cp, long long K, const double *x0,
                       const double *start, const double *c0, double ci, long long j,
                       const double *dist, double speed, double min_tf, const double *goal,
                       double goal_dist, long long *sel, double *res, long long cap,
                       double *tf_out, long long *counts) {
    long long m = 0, k;
    for (k = 0; k < K; k++)
        if (c0[k] > ci && k != j) sel[m++] = k;
    for (k = 0; k < m + (goal != NULL); k++) {
        double t = (k < m ? dist[sel[k]] : goal_dist) / speed;
        tf_out[k] = (t != t || t > min_tf) ? t : min_tf;    /* np.maximum(t, min_tf) */
    }
    return rewire_batch(cp, x0, start, sel, m, goal, tf_out, res, cap, counts);
}
