#include "kernels.h"

/* ---------------------------------------------------------------- uniform grid index */
/* GridIndex (kinorrt/world/grid.py): points X (dim, cap) row-major, binned into a uniform
 * grid G of cells of side g[2 dim] from the corner g[0..dim) (g[dim..2 dim): 1 / side),
 * nc[a] cells along axis a (coordinates clamped to the first / last cell). The points of
 * the last build are stored by cell (counting sort): cell c holds the ids sid[start[c] ..
 * start[c + 1]) and their coordinates, contiguous, in the rows of sxy (m, dim); points added
 * since are in per-cell linked lists head[c] (-1: empty), next[id]. A point within r of q
 * lies in the cells of q +- r along every axis (binning is monotone), so within scans
 * those; nearest scans shells of cells around q's cell until the next shell cannot hold a
 * nearer point. Squared distances are summed in the order of NearestIndex._d2. */

static long long grid_bin(const double *g, const long long *nc, long long dim, long long a,
                          double x) {
    double f = floor((x - g[a]) * g[dim + a]);
    if (!(f >= 0.0)) return 0;              /* also NaN */
    if (f >= (double)(nc[a] - 1)) return nc[a] - 1;
    return (long long)f;
}

static long long grid_cell(const double *g, const long long *nc, long long dim,
                           const double *X, long long cap, long long j) {
    long long a, cell = 0;
    for (a = 0; a < dim; a++) cell = cell * nc[a] + grid_bin(g, nc, dim, a, X[a * cap + j]);
    return cell;
}

/* the stored part: ids [0, n) by cell into start (ncells + 1), sid (n), sxy (n, dim); the
 * lists head (ncells) emptied */
long long kr_grid_build(const double *X, long long cap, long long dim, long long n,
                        const double *g, const long long *nc, long long *start,
                        long long *sid, double *sxy, long long *head, long long *tmp) {
    long long a, c, j, ncells = 1;
    for (a = 0; a < dim; a++) ncells *= nc[a];
    for (c = 0; c <= ncells; c++) start[c] = 0;
    for (j = 0; j < n; j++) {
        tmp[j] = grid_cell(g, nc, dim, X, cap, j);
        start[tmp[j] + 1]++;
    }
    for (c = 0; c < ncells; c++) { start[c + 1] += start[c]; head[c] = -1; }
    for (j = 0; j < n; j++) {           /* ids ascending within a cell; start[c] advances */
        long long k = start[tmp[j]]++;
        sid[k] = j;
        for (a = 0; a < dim; a++) sxy[k * dim + a] = X[a * cap + j];
    }
    for (c = ncells; c > 0; c--) start[c] = start[c - 1];     /* undo the advance */
    start[0] = 0;
    return n;
}

/* add the ids [lo, hi) to the lists */
long long kr_grid_insert(long long *head, long long *next, const double *X, long long cap,
                         long long dim, long long lo, long long hi, const double *g,
                         const long long *nc) {
    long long j;
    for (j = lo; j < hi; j++) {
        long long cell = grid_cell(g, nc, dim, X, cap, j);
        next[j] = head[cell];
        head[cell] = j;
    }
    return hi - lo;
}

static int grid_cmp(const void *a, const void *b) {
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

static double grid_d2row(const double *p, long long dim, const double *q) {
    long long i;
    double t = p[0] - q[0], d2 = t * t;
    for (i = 1; i < dim; i++) { t = p[i] - q[i]; d2 += t * t; }
    return d2;
}

static double grid_d2col(const double *X, long long cap, long long dim, long long j,
                         const double *q) {
    long long i;
    double t = X[j] - q[0], d2 = t * t;
    for (i = 1; i < dim; i++) { t = X[i * cap + j] - q[i]; d2 += t * t; }
    return d2;
}

/* ids (ascending) with squared distance <= r2 from q, r >= sqrt(r2) the cell range */
long long kr_grid_within(const long long *start, const long long *sid, const double *sxy,
                         const long long *head, const long long *next, const double *X,
                         long long cap, long long dim, const double *g, const long long *nc,
                         const double *q, double r, double r2, long long *out) {
    long long lo[KMAX], hi[KMAX], c[KMAX], a, m = 0;
    if (dim > KMAX) return -1;
    for (a = 0; a < dim; a++) {
        lo[a] = grid_bin(g, nc, dim, a, q[a] - r);
        hi[a] = grid_bin(g, nc, dim, a, q[a] + r);
        c[a] = lo[a];
    }
    for (;;) {
        long long cell = 0, j, k;
        for (a = 0; a < dim; a++) cell = cell * nc[a] + c[a];
        for (k = start[cell]; k < start[cell + 1]; k++)
            if (grid_d2row(sxy + k * dim, dim, q) <= r2) out[m++] = sid[k];
        for (j = head[cell]; j >= 0; j = next[j])
            if (grid_d2col(X, cap, dim, j, q) <= r2) out[m++] = j;
        for (a = dim - 1; a >= 0; a--) {          /* odometer over the cells */
            if (++c[a] <= hi[a]) break;
            c[a] = lo[a];
        }
        if (a < 0) break;
    }
    if (m > 64) qsort(out, (size_t)m, sizeof(long long), grid_cmp);
    else {                              /* insertion sort: cells come nearly in order */
        long long i, j;
        for (i = 1; i < m; i++) {
            long long v = out[i];
            for (j = i; j > 0 && out[j - 1] > v; j--) out[j] = out[j - 1];
            out[j] = v;
        }
    }
    return m;
}

/* the id nearest to q (ties: the lower id), its squared distance in *d2_out; -1 if empty.
 * Shell k: the cells at Chebyshev index distance k from q's cell; with q inside the grid's
 * box their points are farther than (k - 1) side from q (points binned by clamping lie
 * beyond the box, farther still), so the search stops before shell k once (k - 1) side
 * exceeds the best distance. A q outside the box scans every cell. */
long long kr_grid_nearest(const long long *start, const long long *sid, const double *sxy,
                          const long long *head, const long long *next, const double *X,
                          long long cap, long long dim, const double *g, const long long *nc,
                          const double *q, double *d2_out) {
    long long cq[KMAX], lo[KMAX], hi[KMAX], c[KMAX], a, k, kmax = 0, best = -1;
    double best_d2 = INFINITY, side = g[2 * dim];
    int inside = 1;
    if (dim > KMAX) return -1;
    for (a = 0; a < dim; a++) {
        double f = (q[a] - g[a]) * g[dim + a];
        if (!(f >= 0.0 && f <= (double)nc[a])) inside = 0;
        cq[a] = grid_bin(g, nc, dim, a, q[a]);
        if (nc[a] > kmax) kmax = nc[a];
    }
    for (k = 0; k <= kmax; k++) {
        double gap = (double)(k - 1) * side;
        if (inside && best >= 0 && gap > 0.0 && gap * gap > best_d2 * (1.0 + 1e-9))
            break;
        for (a = 0; a < dim; a++) {
            lo[a] = cq[a] - k < 0 ? 0 : cq[a] - k;
            hi[a] = cq[a] + k > nc[a] - 1 ? nc[a] - 1 : cq[a] + k;
            c[a] = lo[a];
        }
        for (;;) {
            int shell = 0;                    /* on the shell: some axis at offset k */
            for (a = 0; a < dim; a++)
                if (c[a] - cq[a] == k || cq[a] - c[a] == k) { shell = 1; break; }
            a = dim - 1;
            if (shell) {
                long long cell = 0, j, s;
                for (a = 0; a < dim; a++) cell = cell * nc[a] + c[a];
                for (s = start[cell]; s < start[cell + 1]; s++) {
                    double d2 = grid_d2row(sxy + s * dim, dim, q);
                    j = sid[s];
                    if (d2 < best_d2 || (d2 == best_d2 && j < best)) { best_d2 = d2; best = j; }
                }
                for (j = head[cell]; j >= 0; j = next[j]) {
                    double d2 = grid_d2col(X, cap, dim, j, q);
                    if (d2 < best_d2 || (d2 == best_d2 && j < best)) { best_d2 = d2; best = j; }
                }
                a = dim - 1;
                if (++c[a] <= hi[a]) continue;
            } else if (c[a] < cq[a] + k && cq[a] + k <= hi[a]) {
                c[a] = cq[a] + k;             /* interior: jump to the shell's far side */
                continue;
            }
            c[a] = lo[a];
            for (a = a - 1; a >= 0; a--) {
                if (++c[a] <= hi[a]) break;
                c[a] = lo[a];
            }
            if (a < 0) break;
        }
    }
    *d2_out = best_d2;
    return best;
}
