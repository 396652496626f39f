#include "kernels.h"

/* ---------------------------------------------------------------- K(t) table search */
/* The certified arrival-time search over a K(t) table: the C passes of
 * kinorrt/steering/ktable.py (KTable.coefficients, .locate, .certify; the method and what it
 * proves are in that module's docstring). The same floating-point operations in the same
 * order as the twin (compiled without fused multiply-adds; libm's exp), so the two agree bit
 * for bit. The table's arrays are arguments (KtabParams), nothing is model-specific. */

/* (F, F', F'') at tau = u in cell c: t(u) + sum_j f_j T_j(u) and its derivatives */
static double kt_eval(const KtabParams *p, const double *fc, long long c, double u,
                      double *d1, double *d2)
{
    double lh = p->lh[c];
    double t = exp(p->lm[c] + lh * u);
    double p0 = fc[0], p1 = 0.0, p2 = 0.0;
    double a0 = 1.0, a1 = 0.0, a2 = 0.0, b0 = u, b1 = 1.0, b2 = 0.0;
    for (long long j = 1; j <= p->d; j++) {
        double cj = fc[j];
        p0 += cj * b0;
        p1 += cj * b1;
        p2 += cj * b2;
        double n0 = 2.0 * u * b0 - a0;
        double n1 = 2.0 * b0 + 2.0 * u * b1 - a1;
        double n2 = 4.0 * b1 + 2.0 * u * b2 - a2;
        a0 = b0; a1 = b1; a2 = b2; b0 = n0; b1 = n1; b2 = n2;
    }
    *d1 = t * lh + p1;
    *d2 = (t * lh) * lh + p2;
    return t + p0;
}

/* F at tau = u in cell c (Clenshaw; the locate pass's samples) */
static double kt_value(const KtabParams *p, const double *fc, long long c, double u)
{
    double b1 = 0.0, b2 = 0.0;
    for (long long j = p->d; j > 0; j--) {
        double b0 = fc[j] + (2.0 * u) * b1 - b2;
        b2 = b1;
        b1 = b0;
    }
    return exp(p->lm[c] + p->lh[c] * u) + (fc[0] + u * b1 - b2);
}

/* Newton with backtracking from u in cell c; returns F, sets u, F', F'' */
static double kt_newton(const KtabParams *p, const double *fc, long long c, double *uio,
                        double *f1o, double *f2o)
{
    double u = *uio, F1, F2;
    double F = kt_eval(p, fc, c, u, &F1, &F2);
    for (long long it = 0; it < p->newton; it++) {
        if (!(F2 > 0)) break;
        double step = F1 / F2;
        int moved = 0;
        for (int k = 0; k < 5; k++) {
            double un = fmin(1.0, fmax(-1.0, u - step));
            if (un == u) break;
            double G1, G2;
            double G = kt_eval(p, fc, c, un, &G1, &G2);
            if (G <= F) {
                u = un; F = G; F1 = G1; F2 = G2; moved = 1;
                break;
            }
            step = 0.5 * step;
        }
        if (!moved || fabs(step) < 1e-14) break;
    }
    *uio = u; *f1o = F1; *f2o = F2;
    return F;
}

#define KT_PB 8      /* pairs per block of the product */
#define KT_QB 128    /* columns per chunk of the product */

void kr_ktable_coef(const KtabParams *p, long long K, const double *raw, double *f,
                    double *e, double *lb)
{
    long long N = p->N, nc = p->nc, R = p->nc * (p->d + 1), M = p->M;
    double *qbuf = malloc(sizeof(double) * (size_t)(KT_PB * M));
    double z[KT_PB][KT_NMAX];
    if (!qbuf) {                       /* no memory: every pair uncertified (NaN bounds) */
        for (long long q = 0; q < K * nc; q++) { e[q] = INFINITY; lb[q] = NAN; }
        for (long long q = 0; q < K * R; q++) f[q] = NAN;
        return;
    }
    for (long long k0 = 0; k0 < K; k0 += KT_PB) {
        long long nb = K - k0 < KT_PB ? K - k0 : KT_PB;
        for (long long b = 0; b < nb; b++) {
            const double *r = raw + (k0 + b) * N;
            for (long long i = 0; i < N; i++) z[b][i] = 0.0;
            for (long long l = 0; l < N; l++)
                for (long long i = 0; i < N; i++) z[b][i] += r[l] * p->zmap[i * N + l];
            for (long long m = 0; m < M; m++) qbuf[m * KT_PB + b] = z[b][p->iu0[m]] * z[b][p->iu1[m]];
        }
        /* f[k][q] = sum_m q_m T[m][q], m ascending for every element (as the twin) */
        for (long long q0 = 0; q0 < R; q0 += KT_QB) {
            long long nq = R - q0 < KT_QB ? R - q0 : KT_QB;
            for (long long b = 0; b < nb; b++) {
                double *fk = f + (k0 + b) * R + q0;
                for (long long q = 0; q < nq; q++) fk[q] = 0.0;
            }
            long long m = 0;
            /* four m per sweep: fk[q] + q0 T0 + q1 T1 + ... rounds exactly as four sweeps */
            for (; m + 4 <= M; m += 4) {
                const double *T0 = p->T + m * R + q0, *T1 = T0 + R, *T2 = T1 + R, *T3 = T2 + R;
                for (long long b = 0; b < nb; b++) {
                    double a0 = qbuf[m * KT_PB + b], a1 = qbuf[(m + 1) * KT_PB + b];
                    double a2 = qbuf[(m + 2) * KT_PB + b], a3 = qbuf[(m + 3) * KT_PB + b];
                    double *fk = f + (k0 + b) * R + q0;
                    for (long long q = 0; q < nq; q++)
                        fk[q] = (((fk[q] + a0 * T0[q]) + a1 * T1[q]) + a2 * T2[q]) + a3 * T3[q];
                }
            }
            for (; m < M; m++) {
                const double *Tm = p->T + m * R + q0;
                for (long long b = 0; b < nb; b++) {
                    double qm = qbuf[m * KT_PB + b];
                    double *fk = f + (k0 + b) * R + q0;
                    for (long long q = 0; q < nq; q++) fk[q] += qm * Tm[q];
                }
            }
        }
        for (long long b = 0; b < nb; b++) {
            long long k = k0 + b;
            const double *fk = f + k * R;
            double *ek = e + k * nc, *lk = lb + k * nc;
            for (long long c = 0; c < nc; c++) {
                double ec = 0.0, s1 = 0.0;
                for (long long i = 0; i < N; i++) ec += (z[b][i] * z[b][i]) * p->Wd[c * N + i];
                for (long long i = 0; i < N; i++) s1 += fabs(z[b][i]) * p->Sc[c * N + i];
                ec += (p->cab[c] * s1) * s1;
                if (p->bad[c]) ec = INFINITY;
                const double *fc = fk + c * (p->d + 1);
                double l = p->lo[c] + fc[0];
                for (long long j = 1; j <= p->d; j++) l = l - fabs(fc[j]);
                ek[c] = ec;
                lk[c] = l - ec;
            }
        }
    }
    free(qbuf);
}

void kr_ktable_locate(const KtabParams *p, long long K, const double *f, const double *lb,
                      double *out)
{
    long long nc = p->nc, D = p->d + 1;
    unsigned char seen[KT_CMAX];
    for (long long k = 0; k < K; k++) {
        const double *fk = f + k * nc * D, *lk = lb + k * nc;
        double *o = out + k * 5;
        o[0] = NAN; o[1] = -1.0; o[2] = NAN; o[3] = NAN; o[4] = NAN;
        memset(seen, 0, (size_t)nc);
        double best = INFINITY, bu = 0.0;
        long long bc = -1;
        for (;;) {
            long long c = -1;
            double lmin = best;
            for (long long i = 0; i < nc; i++)
                if (!seen[i] && lk[i] < lmin) { c = i; lmin = lk[i]; }
            if (c < 0) break;
            seen[c] = 1;
            for (long long s = 0; s < p->samples; s++) {
                double u = -1.0 + 2.0 * (double)s / (double)(p->samples - 1);
                double v = kt_value(p, fk + c * D, c, u);
                if (v < best) { best = v; bc = c; bu = u; }
            }
        }
        if (bc < 0) continue;
        double u = bu, F1, F2;
        double F = kt_newton(p, fk + bc * D, bc, &u, &F1, &F2);
        long long c = bc;
        long long nb = u == 1.0 ? bc + 1 : u == -1.0 ? bc - 1 : -1;
        if (nb >= 0 && nb < nc) {
            double v = -u, G1, G2;
            double G = kt_newton(p, fk + nb * D, nb, &v, &G1, &G2);
            if (G < F) { F = G; u = v; F1 = G1; F2 = G2; c = nb; }
        }
        double t = fmin(p->edges[c + 1], fmax(p->edges[c], exp(p->lm[c] + p->lh[c] * u)));
        o[0] = u; o[1] = (double)c; o[2] = t; o[3] = F1; o[4] = F2;
    }
}

/* every point of cell c proven >= thr (the branch and bound of ktable.py's _cell_ok) */
static int kt_cell_ok(const KtabParams *p, const double *fc, long long c, double e, double thr)
{
    double lh = p->lh[c], tb = p->hi[c], A[4] = {0.0, 0.0, 0.0, 0.0};
    long long D = p->d + 1;
    for (long long j = 0; j < D; j++) {
        double aj = fabs(fc[j]);
        for (int k = 0; k < 4; k++) A[k] += aj * p->tmax[k * D + j];
    }
    double M3 = A[3] + ((tb * lh) * lh) * lh;
    double rf = p->rnd * (((A[0] + tb) + (A[1] + tb * lh)) + (A[2] + (tb * lh) * lh));
    double su[KT_STACK], sh[KT_STACK];
    long long top = 0, evals = 0;
    su[top] = 0.0; sh[top] = 1.0; top++;
    while (top > 0) {
        top--;
        double u = su[top], h = sh[top], F1, F2;
        if (++evals > p->max_evals) return 0;
        double F = kt_eval(p, fc, c, u, &F1, &F2);
        if (F + e + rf < thr) return 0;
        double q;
        if (F2 > 0 && fabs(F1) < F2 * h) q = -(F1 * F1) / (2.0 * F2);
        else q = -fabs(F1) * h + (0.5 * F2) * h * h;
        if (F + q - M3 * h * h * h / 6.0 - e - rf >= thr) continue;
        if (!(h > p->hmin) || top + 2 > KT_STACK) return 0;
        h = 0.5 * h;
        su[top] = u + h; sh[top] = h; top++;
        su[top] = u - h; sh[top] = h; top++;
    }
    return 1;
}

void kr_ktable_certify(const KtabParams *p, long long K, const double *f, const double *e,
                       const double *lb, const double *thr, long long *ok)
{
    long long nc = p->nc, D = p->d + 1;
    for (long long k = 0; k < K; k++) {
        double th = thr[k];
        ok[k] = 0;
        if (!(th == th)) continue;
        int good = 1;
        for (long long c = 0; c < nc; c++) {
            if (p->lo[c] >= th || lb[k * nc + c] >= th) continue;
            double ec = e[k * nc + c];
            if (!isfinite(ec) || !kt_cell_ok(p, f + (k * nc + c) * D, c, ec, th)) {
                good = 0;
                break;
            }
        }
        ok[k] = good;
    }
}
