/*
 * clustering.c - the merges of the multi-person association's clustering
 * (rumpl_ros.pipeline.multi_association._merge_clusters) in one C99 call (through ctypes).
 *
 * Constrained average linkage over N clusters (initially one per detection), with
 *   state (N,N,3) f64 per pair of clusters: summed rank cost of their known pairs (metres),
 *                 number of known pairs, veto (inf: they may not merge, else 0),
 *   link  (N,N)   f64 mean rank cost of each pair, inf where they may not merge.
 * Repeatedly: the first smallest link in row-major order (numpy's argmin), stop when it is inf;
 * with (i, j) its row and column sorted (i < j), merge cluster j into i:
 *   state[i] += state[j]; state[:, j, 2] = inf;
 *   row = fmin(total / count + veto, inf) over state[i]  (inf where vetoed or 0 / 0 gives NaN);
 *   row[i] = inf; link[i] = link[:, i] = row; link[j] = link[:, j] = inf; state[:, i] = state[i].
 * Finally each detection's label is the smallest detection index of its cluster.
 *
 * The arithmetic is the numpy code's element by element (one add per state element, one divide
 * and one add per link), so state, link and the labels are the reference's to the last bit; both
 * arrays are updated in place as there. The first smallest link is found from a per-row cache
 * (each row's first smallest value and its column), updated for the rows and columns a merge
 * changes: the same (row, column) as a scan of the whole matrix.
 *
 * Inputs the kernel declines (RUMPL_ERR_DECLINED): a NaN in link (numpy's argmin would take the
 * first NaN); the caller then runs the numpy reference. Merges never create one (fmin).
 *
 * Every array is C-contiguous:
 *   in/out   state (N,N,3) f64, link (N,N) f64
 *   outputs  label (N) i64
 *
 * Plain C99; the Python C API is used only for the empty module init that lets setuptools build
 * this file as an extension. Build without -ffast-math (NaN / inf must behave as in numpy) and
 * without FP contraction, see setup.py.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#if defined(_WIN32)
#define RUMPL_API __declspec(dllexport)
#else
#define RUMPL_API __attribute__((visibility("default")))
#endif

/* Bump whenever an exported signature or its meaning changes (checked by the loader). */
#define RUMPL_CLUSTERING_ABI 1

/* Return codes of rumpl_merge_clusters (0: success). */
#define RUMPL_ERR_ARGS (-1)
#define RUMPL_ERR_DECLINED (-2)
#define RUMPL_ERR_MEMORY (-3)

RUMPL_API int64_t rumpl_clustering_abi(void)
{
    return RUMPL_CLUSTERING_ABI;
}

/* The first smallest value of row r of link (n columns) and its column. */
static void row_min(const double *row, int64_t n, double *value, int64_t *col)
{
    double best = row[0];
    int64_t at = 0;
    for (int64_t c = 1; c < n; ++c) {
        if (row[c] < best) {
            best = row[c];
            at = c;
        }
    }
    *value = best;
    *col = at;
}

RUMPL_API int64_t rumpl_merge_clusters(int64_t n, double *state, double *link, int64_t *label)
{
    if (n <= 0 || !state || !link || !label) {
        return RUMPL_ERR_ARGS;
    }
    for (int64_t f = 0; f < n * n; ++f) {
        if (isnan(link[f])) {
            return RUMPL_ERR_DECLINED;
        }
    }
    double *min_value = malloc((size_t)n * sizeof *min_value);
    int64_t *min_col = malloc((size_t)n * sizeof *min_col);
    if (!min_value || !min_col) {
        free(min_value);
        free(min_col);
        return RUMPL_ERR_MEMORY;
    }
    for (int64_t d = 0; d < n; ++d) {
        label[d] = d;
        row_min(link + d * n, n, &min_value[d], &min_col[d]);
    }
    const int64_t s = 3 * n; /* stride of a state row */
    for (;;) {
        /* numpy's argmin: the first row holding the smallest value, its first column of it */
        int64_t r = 0;
        for (int64_t q = 1; q < n; ++q) {
            if (min_value[q] < min_value[r]) {
                r = q;
            }
        }
        if (min_value[r] == INFINITY) {
            break;
        }
        int64_t i = r, j = min_col[r];
        if (j < i) {
            int64_t t = i;
            i = j;
            j = t;
        }
        double *si = state + i * s;
        const double *sj = state + j * s;
        for (int64_t e = 0; e < s; ++e) { /* state[i] += state[j] */
            si[e] += sj[e];
        }
        for (int64_t q = 0; q < n; ++q) { /* state[:, j, 2] = inf */
            state[q * s + 3 * j + 2] = INFINITY;
        }
        double *li = link + i * n;
        for (int64_t c = 0; c < n; ++c) { /* link[i] = row */
            double v = si[3 * c] / si[3 * c + 1] + si[3 * c + 2];
            li[c] = isnan(v) ? INFINITY : v; /* np.fmin(v, inf) */
        }
        li[i] = INFINITY;
        li[j] = INFINITY; /* link[:, j] = inf */
        double *lj = link + j * n;
        for (int64_t c = 0; c < n; ++c) { /* link[j] = inf */
            lj[c] = INFINITY;
        }
        for (int64_t q = 0; q < n; ++q) { /* state[:, i] = state[i] */
            if (q != i) {
                double *sq = state + q * s + 3 * i;
                sq[0] = si[3 * q];
                sq[1] = si[3 * q + 1];
                sq[2] = si[3 * q + 2];
            }
        }
        label[j] = i;
        for (int64_t q = 0; q < n; ++q) { /* link[:, i] = row, link[:, j] = inf; the row caches */
            if (q == i || q == j) {
                continue;
            }
            double *lq = link + q * n;
            lq[i] = li[q];
            lq[j] = INFINITY;
            if (min_col[q] == i || min_col[q] == j) {
                row_min(lq, n, &min_value[q], &min_col[q]);
            } else if (lq[i] < min_value[q] || (lq[i] == min_value[q] && i < min_col[q])) {
                min_value[q] = lq[i];
                min_col[q] = i;
            }
        }
        row_min(li, n, &min_value[i], &min_col[i]);
        min_value[j] = INFINITY;
        min_col[j] = 0;
    }
    for (int64_t d = 0; d < n; ++d) { /* label[d] <= d, so its label is final by now */
        label[d] = label[label[d]];
    }
    free(min_value);
    free(min_col);
    return 0;
}

static struct PyModuleDef clustering_module = {PyModuleDef_HEAD_INIT, "_clustering", NULL, -1, NULL, NULL, NULL, NULL,
                                               NULL};

PyMODINIT_FUNC PyInit__clustering(void)
{
    return PyModule_Create(&clustering_module);
}
