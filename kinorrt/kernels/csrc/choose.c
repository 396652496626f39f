#include "kernels.h"

/* ---------------------------------------------------------------- ChooseParent */
/* a < b with NaN above everything (the order of numpy's sort) */
static int before(double a, double b) { return a < b || (b != b && a == a); }

/* entry i before entry j in the order (key, index): numpy's stable sort of 0..k-1 */
static int first(const double *key, long long i, long long j) {
    return before(key[i], key[j]) || (!before(key[j], key[i]) && i < j);
}

/* sort idx[0..k) in the order (key, index) (merge sort; tmp holds k entries) */
static void sort_by_key(long long *idx, long long k, const double *key, long long *tmp) {
    long long w, i;
    for (w = 1; w < k; w *= 2) {
        for (i = 0; i < k; i += 2 * w) {
            long long a = i, am = i + w < k ? i + w : k, b = am, bm = i + 2 * w < k ? i + 2 * w : k,
                      o = i;
            while (a < am && b < bm) tmp[o++] = first(key, idx[b], idx[a]) ? idx[b++] : idx[a++];
            while (a < am) tmp[o++] = idx[a++];
            while (b < bm) tmp[o++] = idx[b++];
        }
        memcpy(idx, tmp, (size_t)k * sizeof(long long));
    }
}

/* bring the m entries of idx[pos..k) first in the order (key, index) to idx[pos..pos+m),
 * in that order (selection: m passes; the rest stays in some order) */
static void select_first(long long *idx, long long pos, long long m, long long k,
                         const double *key) {
    long long i, j;
    for (i = pos; i < pos + m && i < k; i++) {
        long long b = i, t;
        for (j = i + 1; j < k; j++)
            if (first(key, idx[j], idx[b])) b = j;
        t = idx[i]; idx[i] = idx[b]; idx[b] = t;
    }
}

#define SELECT_MAX 24      /* candidates ordered by selection before one full sort */

/* Steer the candidates rows[0..m) (x0 rows) to tg (at the arrival times tfs[rows] when
 * cp->at); the valid one of least total c0 + cost below *best: its row in x0, its edge
 * (ROW_WIDTH) copied to out, *best set; or -1 (-2 if a called function failed). */
static long long first_valid(const ChooseParams *cp, const long long *rows, long long m,
                             const double *x0, const double *tg, const double *tfs,
                             const double *c0, double *best, double *out, long long *counts) {
    long long n = cp->n, tw = cp->tw, i, q, o, width = 0, found = -1;
    for (o = 0; o < cp->nout; o++) width += cp->widths[o];
    double *xin = malloc(sizeof(double) * (size_t)(m * (n + tw) + m * width + 2 * m));
    long long *ord = malloc(sizeof(long long) * (size_t)(2 * m));
    if (!xin || !ord) { free(xin); free(ord); return -2; }
    double *tin = xin + m * n, *res = tin + m * tw, *tot = res + m * width, *tfin = tot + m;
    const double *in[3] = {xin, tin, tfin};
    double *outs[NOUT_MAX];
    long long off = 0;
    for (o = 0; o < cp->nout && o < NOUT_MAX; o++) {
        outs[o] = res + off;
        off += m * cp->widths[o];
    }
    for (i = 0; i < m; i++) {
        memcpy(xin + i * n, x0 + rows[i] * n, sizeof(double) * (size_t)n);
        memcpy(tin + i * tw, tg, sizeof(double) * (size_t)tw);
        if (cp->at) tfin[i] = tfs[rows[i]];
    }
    counts[C_STEER] += 1;
    counts[C_CAND] += m;
    if (cp->steer(m, in, outs)) { free(xin); free(ord); return -2; }
    const long long a = cp->at ? -1 : 0;        /* outs index of tf (-1: the input) */
    const double *tf = cp->at ? tfin : outs[0], *cost = outs[a + 1], *lam = outs[a + 4];
    for (i = 0; i < m; i++) {
        tot[i] = c0[rows[i]] + cost[i];
        ord[i] = i;
        if (cost[i] != cost[i]) counts[C_NAN] += 1;   /* sorted last, never accepted */
    }
    sort_by_key(ord, m, tot, ord + m);
    for (i = 0; i < m; i++) {
        q = ord[i];
        if (!(tot[q] < *best)) break;
        const double *l = lam + q * n;
        int ok;
        counts[C_CHECK] += 1;
        ok = kr_edge(cp->poly, cp->ep, x0 + rows[q] * n, l, tf[q]);
        if (ok >= 0) {
            counts[C_KERNEL] += 1;
            if (ok == KR_OBSTACLE) counts[C_REJ_KERNEL] += 1;
            else if (ok == KR_DOMAIN) counts[C_REJ_DOMAIN] += 1;
            else if (ok == KR_STATE) counts[C_REJ_STATE] += 1;
            else if (ok == KR_INPUT) counts[C_REJ_INPUT] += 1;
            ok = ok == KR_VALID;
        } else {
            ok = cp->undecided(rows[q], l, tf[q]);
            if (ok < 0) { free(xin); free(ord); return -2; }
            if (!ok) counts[C_REJ_CB] += 1;
        }
        if (ok) {
            *best = tot[q];
            found = rows[q];
            out[0] = tf[q];
            out[1] = cost[q];
            out[2] = outs[a + 2][q];
            out[3] = outs[a + 3][q];
            memcpy(out + 4, lam + q * n, sizeof(double) * (size_t)n);
            memcpy(out + 4 + n, outs[a + 5] + q * n, sizeof(double) * (size_t)n);
            break;
        }
    }
    free(xin);
    free(ord);
    return found;
}

static int by_index(const void *a, const void *b) {
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

/* ChooseParent with the exact test (kinorrt.planners.connect._choose_exact): candidates
 * x0 (K, n) to the target tg (tw,), costs-to-come c0; candidates in increasing c0 +
 * estimate steered in batches of chunk, 2 chunk, ... until one is valid; the rest that the
 * exact test lets beat it steered in one more batch. Returns the chosen row (its steering
 * outputs in out, then its total), -1 for none, -2 on a failure of a called function or
 * of memory. */
long long kr_choose(const ChooseParams *cp, long long K, const double *x0, const double *tg,
                    const double *c0, long long chunk, double safety, double *out,
                    long long *counts) {
    const ExactParams *ex = cp->ex;
    long long N1 = ex->N + 1, i, pos = 0, size = chunk, found = -1, nr = 0,
              width = ROW_WIDTH(cp->n);
    double *h = malloc(sizeof(double) * (size_t)(K * N1 + 3 * K));
    double *key = h + K * N1, *slack = key + K, *est = slack + K;
    long long *order = malloc(sizeof(long long) * (size_t)(3 * K));
    long long *tmp = order + K, *rest = tmp + K;
    unsigned char *keep = malloc((size_t)K + 1);
    double best = INFINITY;
    if (!h || !order || !keep || kr_exact_h(ex, K, x0, cp->n, tg, 0, h)) {
        free(h);
        free(order);
        free(keep);
        return -2;
    }
    kr_exact_est(ex, K, h, est);
    for (i = 0; i < K; i++) { key[i] = c0[i] + est[i]; order[i] = i; }
    int sorted = 0;                /* only the batches steered need to be in order */
    while (found == -1 && pos < K) {
        long long m = K - pos < size ? K - pos : size;
        if (!sorted && pos + m > SELECT_MAX) {
            sort_by_key(order + pos, K - pos, key, tmp);
            sorted = 1;
        } else if (!sorted) {
            select_first(order, pos, m, K, key);
        }
        found = first_valid(cp, order + pos, m, x0, tg, NULL, c0, &best, out, counts);
        pos += size;
        size *= 2;
    }
    if (found >= 0 && pos < K) {
        for (i = pos; i < K; i++)
            if (c0[order[i]] < best) { rest[nr] = order[i]; slack[nr] = best - c0[order[i]]; nr++; }
        if (nr) {
            long long kept = 0;
            kr_exact_keep(ex, nr, h, K, rest, slack, safety, keep);
            for (i = 0; i < nr; i++) if (keep[i]) rest[kept++] = rest[i];
            counts[C_PRUNED] += nr - kept;
            nr = kept;
        }
        if (nr) {          /* first_valid writes out and best only when it finds a better */
            long long better;
            qsort(rest, (size_t)nr, sizeof(long long), by_index);   /* rest.sort() */
            better = first_valid(cp, rest, nr, x0, tg, NULL, c0, &best, out, counts);
            if (better != -1) found = better;
        }
    }
    if (found >= 0) out[width] = best;
    free(h);
    free(order);
    free(keep);
    return found;
}

/* ---------------------------------------------------------------- delayed variants */
/* ChooseParent of the delayed variants: every candidate x0 (K, n) steered to tg at its
 * heuristic arrival time tf[k] (cp->steer is <kind>_cost, cp->at = 1), then checked in
 * increasing c0 + cost until one is valid. Returns its row (edge and total in out, as
 * kr_choose), -1 for none, -2 on a failure. */
long long kr_choose_at(const ChooseParams *cp, long long K, const double *x0, const double *tg,
                       const double *c0, const double *tf, double *out, long long *counts) {
    long long *rows = malloc(sizeof(long long) * (size_t)(K + 1)), i, found;
    double best = INFINITY;
    if (!rows) return -2;
    for (i = 0; i < K; i++) rows[i] = i;
    found = K ? first_valid(cp, rows, K, x0, tg, tf, c0, &best, out, counts) : -1;
    if (found >= 0) out[ROW_WIDTH(cp->n)] = best;
    free(rows);
    return found;
}
