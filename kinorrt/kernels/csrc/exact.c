#include "kernels.h"

/* ---------------------------------------------------------------- exact cost test */
/* h is stored by columns: h[m * K + k] is coefficient m of edge k (as ExactCost.h). Loops run
 * over blocks of BLK edges innermost, so the compiler vectorises them. */

/* h (N + 1, K) of the edges x0[k * sx] -> tg[k * st] (a stride 0 repeats one row).
 * Returns 0, or -1 when out of memory. */
int kr_exact_h(const ExactParams *p, long long K, const double *x0, long long sx,
               const double *tg, long long st, double *h) {
    long long n = p->n, r = p->r, E = p->E, N1 = p->N + 1, er = E * r, k0, kk, a, l, e, f, i, m;
    double (*X)[BLK] = malloc(sizeof(double) * BLK * (size_t)(n + r + er + N1));
    if (!X) return -1;
    double (*W)[BLK] = X + n + r, (*H)[BLK] = W + er;
    for (k0 = 0; k0 < K; k0 += BLK) {
        long long nb = K - k0 < BLK ? K - k0 : BLK;
        for (kk = 0; kk < nb; kk++) {               /* start and target by columns */
            const double *x = x0 + (k0 + kk) * sx, *t = tg + (k0 + kk) * st;
            for (a = 0; a < n; a++) X[a][kk] = x[a];
            for (a = 0; a < r; a++) X[n + a][kk] = t[a];
        }
        for (l = 0; l < er; l++) {
            double *w = W[l];
            for (kk = 0; kk < nb; kk++) w[kk] = p->cst[l];
            for (a = 0; a < n + r; a++) {
                const double c = a < n ? p->M[a * er + l] : p->T[(a - n) * er + l];
                const double *xa = X[a];
                if (c != 0.0) for (kk = 0; kk < nb; kk++) w[kk] += c * xa[kk];
            }
        }
        for (m = 0; m < N1; m++) for (kk = 0; kk < nb; kk++) H[m][kk] = 0.0;
        for (e = 0; e < E; e++)
            for (f = 0; f < E; f++)
                for (i = 0; i < r; i++) {
                    const double *we = W[e * r + i], *wf = W[f * r + i];
                    double *hm = H[e + f];
                    for (kk = 0; kk < nb; kk++) hm[kk] += we[kk] * wf[kk];
                }
        for (kk = 0; kk < nb; kk++) H[p->b2 + 1][kk] += 1.0;
        for (m = 0; m < N1; m++)
            for (kk = 0; kk < nb; kk++) h[m * K + k0 + kk] = H[m][kk];
    }
    free(X);
    return 0;
}

/* est[k]: the least value of c at the coarse GRID times of edge k and at the GRID times
 * within `reach` indices of the best of them */
void kr_exact_est(const ExactParams *p, long long K, const double *h, double *est) {
    long long N1 = p->N + 1, k0, kk, g, m, c, d;
    for (k0 = 0; k0 < K; k0 += BLK) {
        long long nb = K - k0 < BLK ? K - k0 : BLK, arg[BLK];
        double best[BLK], acc[BLK];
        for (kk = 0; kk < nb; kk++) { best[kk] = INFINITY; arg[kk] = p->coarse[0]; }
        for (c = 0; c < p->ncoarse; c++) {
            g = p->coarse[c];
            const double *vg = p->vgrid + g * N1;
            for (kk = 0; kk < nb; kk++) acc[kk] = 0.0;
            for (m = 0; m < N1; m++) {
                const double v = vg[m], *hm = h + m * K + k0;
                for (kk = 0; kk < nb; kk++) acc[kk] += v * hm[kk];
            }
            for (kk = 0; kk < nb; kk++)
                if (acc[kk] < best[kk]) { best[kk] = acc[kk]; arg[kk] = g; }
        }
        for (kk = 0; kk < nb; kk++) {
            double b = best[kk];
            for (d = -p->reach; d <= p->reach; d++) {
                g = arg[kk] + d;
                if (g < 0 || g >= p->grid) continue;
                const double *vg = p->vgrid + g * N1;
                double v = 0.0;
                for (m = 0; m < N1; m++) v += vg[m] * h[m * K + k0 + kk];
                if (v < b) b = v;
            }
            est[k0 + kk] = b;
        }
    }
}

/* keep[k] = 1 unless the Bernstein coefficients of P_k on [0, 1], or on every piece, are all
 * >= 0, where P_k(u) = h_k(s u) / s^b2 - s u^b2 at the slack s = slack[k] (1 + safety) +
 * 1e-12. Edge k is column rows[k] of h (Kh columns; rows NULL: column k). */
void kr_exact_keep(const ExactParams *p, long long K, const double *h, long long Kh,
                   const long long *rows, const double *slack, double safety,
                   unsigned char *keep) {
    long long N1 = p->N + 1, b2 = p->b2, k0, kk, m, q, j;
    double P[HMAX][BLK], acc[BLK];
    unsigned char neg[BLK];
    for (k0 = 0; k0 < K; k0 += BLK) {
        long long nb = K - k0 < BLK ? K - k0 : BLK;
        double sv[BLK], pw[BLK];
        for (kk = 0; kk < nb; kk++) {               /* P_m = s^(m - b2) h_m */
            sv[kk] = slack[k0 + kk] * (1.0 + safety) + 1e-12;
            pw[kk] = 1.0;
            neg[kk] = 0;
        }
        for (j = 0; j < b2; j++) for (kk = 0; kk < nb; kk++) pw[kk] *= sv[kk];
        for (kk = 0; kk < nb; kk++) pw[kk] = 1.0 / pw[kk];
        for (m = 0; m < N1; m++) {
            if (rows) for (kk = 0; kk < nb; kk++) P[m][kk] = h[m * Kh + rows[k0 + kk]] * pw[kk];
            else for (kk = 0; kk < nb; kk++) P[m][kk] = h[m * Kh + k0 + kk] * pw[kk];
            for (kk = 0; kk < nb; kk++) pw[kk] *= sv[kk];
        }
        for (kk = 0; kk < nb; kk++) P[b2][kk] -= sv[kk];
        for (q = 0; q < N1; q++) {                  /* Bernstein on [0, 1] */
            const double *b = p->bern1 + q * N1;
            for (kk = 0; kk < nb; kk++) acc[kk] = 0.0;
            for (m = 0; m < N1; m++) {
                const double c = b[m];
                for (kk = 0; kk < nb; kk++) acc[kk] += c * P[m][kk];
            }
            for (kk = 0; kk < nb; kk++) neg[kk] |= !(acc[kk] >= 0.0);
        }
        for (kk = 0; kk < nb; kk++) {               /* the others on the pieces */
            if (neg[kk]) {
                int any = 0;
                for (q = 0; q < p->pieces * N1 && !any; q++) {
                    const double *b = p->bern + q * N1;
                    double v = 0.0;
                    for (m = 0; m < N1; m++) v += b[m] * P[m][kk];
                    any = !(v >= 0.0);
                }
                neg[kk] = (unsigned char)any;
            }
            keep[k0 + kk] = neg[kk];
        }
    }
}
