#include "kernels.h"

/* ---------------------------------------------------------------- radius query */
/* ids j in [lo, hi) (ascending) with |X[:, j] - q|^2 <= r2; X is (dim, cap) row-major.
 * The squared distance is summed in the order of NearestIndex._d2. Returns the count. */
long long kr_within(const double *X, long long cap, long long dim, long long lo, long long hi,
                    const double *q, double r2, long long *out) {
    long long j0, jj, i, c = 0;
    double d2[BLK];
    for (j0 = lo; j0 < hi; j0 += BLK) {
        long long nb = hi - j0 < BLK ? hi - j0 : BLK;
        const double *x = X + j0, q0 = q[0];
        for (jj = 0; jj < nb; jj++) { double t = x[jj] - q0; d2[jj] = t * t; }
        for (i = 1; i < dim; i++) {
            const double *xi = X + i * cap + j0, qi = q[i];
            for (jj = 0; jj < nb; jj++) { double t = xi[jj] - qi; d2[jj] += t * t; }
        }
        for (jj = 0; jj < nb; jj++) { out[c] = j0 + jj; c += d2[jj] <= r2; }
    }
    return c;
}
