/*
 * lift_prep.c - the lifter's per-call preprocessing as one C99 kernel (called through ctypes).
 *
 * Computes exactly what rumpl_ros.model.features.build_inputs computes on its default path
 * (triangulator=None): the robust triangulation of rumpl_ros.geometry.triangulation
 * (_robust_fit with the relative error model, the metric inlier gate, weight power 1), the
 * confidence-weighted recentring, the single-ray guesses, the 14 ray features, the state flags
 * and the other LifterInputs fields. The arithmetic follows the numpy code operation by
 * operation (same formulas, same summation order where numpy's is fixed, same comparisons and
 * NaN / inf handling, the first minimum of equal hypothesis costs), so the results agree to
 * rounding: numpy's matrix products go through BLAS, whose summation order (and use of FMA)
 * depends on the CPU, and asinh is computed here by a vectorisable routine (within 2 ulp, as
 * libm's and numpy's), so bit equality is not promised. Ill-conditioned fits (nearly parallel
 * rays) amplify those roundings in both codes alike.
 *
 * Frames and units: world frame (REP-103), metres; points_norm are undistorted normalised
 * image coordinates; projections are world-to-optical [R | t]. Every array is C-contiguous:
 *
 *   inputs   ray_dirs (B,V,J,3) f64, cam_centres (B,V,3) f64, confidence (B,V,J) f64,
 *            joint_mask (B,V,J) u8 (0/1), points_norm (B,V,J,2) f64, projections (B,V,3,4) f64
 *   outputs  ray_features (B,V,J,14) f32, confidence (B,V,J) f32, init_joints (B,J,3) f32,
 *            init_state (B,J,2) f32, centre_world (B,3) f64, triangulated_world (B,J,3) f64,
 *            observed (B,J) u8, needs_centre (B) u8, in one buffer (rumpl_lift_prep_layout)
 *
 * Persons without a usable recentring weight (no triangulated joint) need the single-view
 * centre guess of features._single_view_centre; the kernel marks them in needs_centre and
 * leaves their centre-dependent outputs to rumpl_lift_features, called once the caller has
 * put their centres into centre_world.
 *
 * Plain C99 and libm; the Python C API is used only for the empty module init that lets
 * setuptools build this file as an extension. Build without -ffast-math (NaN / inf must
 * behave as in numpy) and without FP contraction (no FMA); -fno-math-errno and
 * -fno-trapping-math (no effect on values) let the loops vectorise (setup.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#if defined(_WIN32)
#define RUMPL_API __declspec(dllexport)
#else
#define RUMPL_API __attribute__((visibility("default")))
#endif

/* Bump whenever an exported signature or its meaning changes (checked by the loader). */
#define RUMPL_LIFT_PREP_ABI 2

/* Return codes of rumpl_lift_prep / rumpl_lift_features (>= 0: success). */
#define RUMPL_ERR_ARGS (-1)
#define RUMPL_ERR_PROJECTION (-2)
#define RUMPL_ERR_MEMORY (-3)

/* Cheirality test of the fit errors (numpy: depth > 1e-9). */
#define FRONT_EPS 1e-9
/* Relative det threshold of the Gram solve (numpy: det > 1e-12 tr^3). */
#define DET_EPS 1e-12

/* ------------------------------------------------------------------------------------------- */
/* numpy helpers                                                                               */

/* numpy's float64 add-reduction of n contiguous values (pairwise_sum): sequential below 8
 * values, else 8 interleaved accumulators per block of 128 and halving above. */
static double np_sum(const double *a, int64_t n)
{
    if (n < 8) {
        double res = 0.0;
        for (int64_t i = 0; i < n; i++) {
            res += a[i];
        }
        return res;
    }
    if (n <= 128) {
        double r[8];
        int64_t i;
        for (int k = 0; k < 8; k++) {
            r[k] = a[k];
        }
        for (i = 8; i < n - (n % 8); i += 8) {
            for (int k = 0; k < 8; k++) {
                r[k] += a[i + k];
            }
        }
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) {
            res += a[i];
        }
        return res;
    }
    int64_t n2 = n / 2;
    n2 -= n2 % 8;
    return np_sum(a, n2) + np_sum(a + n2, n - n2);
}

/* np.nan_to_num of one value. */
static double nan_to_num(double x)
{
    if (isnan(x)) {
        return 0.0;
    }
    if (isinf(x)) {
        return x > 0 ? DBL_MAX : -DBL_MAX;
    }
    return x;
}

/* ------------------------------------------------------------------------------------------- */
/* Robust triangulation of one person's J joints (triangulation._robust_fit, default settings) */
/*                                                                                             */
/* The steps run over all J joints at once (joint index innermost, so the compiler can use    */
/* vector instructions and the divisions of different joints overlap); masks are doubles 1/0. */

/* Per-view Gram entries kept (the solve reads these nine of the 4x4 matrix):
 * 0 G00, 1 G01, 2 G02, 3 G03, 4 G11, 5 G12, 6 G13, 7 G22, 8 G23. */
#define NG 9

/* isfinite that vectorises (NaN compares false). */
#define FINITE(x) (fabs(x) <= DBL_MAX)

typedef struct {
    int64_t V, J;
    int64_t npairs;    /* V (V - 1) / 2 hypotheses from view pairs, then the all-view one */
    const int32_t *pi; /* (npairs,) first view of each pair, itertools.combinations order */
    const int32_t *pk; /* (npairs,) second view */
    double conf_thr;   /* views with confidence below this are unusable */
    double thr;        /* metric inlier gate, metres */
    int64_t min_views;
    /* scratch; (V, J) unless noted */
    double *xs0, *xs1;        /* normalised points, 0 where unusable */
    double *use;              /* usable view */
    double *unit, *crel, *c;  /* unit-row weights, relative fit weights, a fit's weights */
    double *g;                /* (V, NG, J) Gram entries */
    double *s;                /* (NG, J) summed Gram entries */
    double *X, *ok;           /* (3, J) a fit's points, (J,) well conditioned */
    double *err, *err_best;   /* fit errors, those of the best hypothesis so far */
    double *terms;            /* MSAC cost terms; (8, J) pairwise partial sums after them */
    double *cost, *best_cost; /* (J,) */
    double *best;             /* (J,) index of the best hypothesis */
    double *inl, *again;      /* inlier views */
    double *Xr, *Xf;          /* (3, J) refitted points, their finite version */
    double *n_usable;         /* (J,) */
    double *lt;               /* (J,) */
} tri_ws;

/* numpy's add-reduction (np_sum) of each column of t (n, J) -> out (J,). */
static void col_sums(const double *restrict t, int64_t n, int64_t J, double *restrict r8, double *restrict out)
{
    if (n < 8) {
        for (int64_t j = 0; j < J; j++) {
            out[j] = 0.0;
        }
        for (int64_t i = 0; i < n; i++) {
            for (int64_t j = 0; j < J; j++) {
                out[j] += t[i * J + j];
            }
        }
    } else if (n <= 128) {
        int64_t i;
        for (int64_t q = 0; q < 8 * J; q++) {
            r8[q] = t[q];
        }
        for (i = 8; i < n - (n % 8); i += 8) {
            for (int64_t q = 0; q < 8 * J; q++) {
                r8[q] += t[i * J + q];
            }
        }
        for (int64_t j = 0; j < J; j++) {
            const double *r = r8 + j;
            out[j] = ((r[0] + r[J]) + (r[2 * J] + r[3 * J])) + ((r[4 * J] + r[5 * J]) + (r[6 * J] + r[7 * J]));
        }
        for (; i < n; i++) {
            for (int64_t j = 0; j < J; j++) {
                out[j] += t[i * J + j];
            }
        }
    } else {
        for (int64_t j = 0; j < J; j++) {
            for (int64_t i = 0; i < n; i++) {
                r8[i] = t[i * J + j]; /* (r8 holds max(8 J, V) values) */
            }
            out[j] = np_sum(r8, n);
        }
    }
}

/* Step 1: usable views, DLT rows r1 = x P2 - P0, r2 = y P2 - P1 and their Gram entries, the
 * fit weights. x: view v, joint j at x[(v J + j) 2]; conf / mask at [v J + j]. */
static void gram_prep(tri_ws *w, const double *restrict P, const double *restrict x, const double *restrict conf,
                     const uint8_t *restrict mask)
{
    const int64_t V = w->V, J = w->J;
    const double conf_thr = w->conf_thr;
    for (int64_t j = 0; j < J; j++) {
        w->n_usable[j] = 0.0;
    }
    for (int64_t v = 0; v < V; v++) {
        const double *p = P + 12 * v;
        const double p00 = p[0], p01 = p[1], p02 = p[2], p03 = p[3];
        const double p10 = p[4], p11 = p[5], p12 = p[6], p13 = p[7];
        const double p20 = p[8], p21 = p[9], p22 = p[10], p23 = p[11];
        double *restrict xs0 = w->xs0 + v * J, *restrict xs1 = w->xs1 + v * J, *restrict use = w->use + v * J;
        double *restrict unit = w->unit + v * J, *restrict crel = w->crel + v * J;
        double *restrict g = w->g + v * NG * J;
        double *restrict nu = w->n_usable;
        const double *restrict xv = x + v * J * 2;
        const double *restrict cv = conf + v * J;
        const uint8_t *restrict mv = mask + v * J;
        for (int64_t j = 0; j < J; j++) {
            const double x0 = xv[2 * j], x1 = xv[2 * j + 1];
            const double wt = mv[j] ? cv[j] : 0.0;
            const double f0 = FINITE(x0) ? 1.0 : 0.0, f1 = FINITE(x1) ? 1.0 : 0.0; /* (selects vectorise) */
            const double fw = FINITE(wt) ? 1.0 : 0.0, fc = wt >= conf_thr ? 1.0 : 0.0;
            const int u = f0 * f1 * fw * fc > 0.0;
            const double a = u ? x0 : 0.0, b = u ? x1 : 0.0;
            const double q0 = a * p20 - p00, q1 = a * p21 - p01, q2 = a * p22 - p02, q3 = a * p23 - p03;
            const double t0 = b * p20 - p10, t1 = b * p21 - p11, t2 = b * p22 - p12, t3 = b * p23 - p13;
            const double g0 = q0 * q0 + t0 * t0, g1 = q0 * q1 + t0 * t1, g2 = q0 * q2 + t0 * t2;
            const double g3 = q0 * q3 + t0 * t3, g4 = q1 * q1 + t1 * t1, g5 = q1 * q2 + t1 * t2;
            const double g6 = q1 * q3 + t1 * t3, g7 = q2 * q2 + t2 * t2, g8 = q2 * q3 + t2 * t3;
            g[j] = g0;
            g[J + j] = g1;
            g[2 * J + j] = g2;
            g[3 * J + j] = g3;
            g[4 * J + j] = g4;
            g[5 * J + j] = g5;
            g[6 * J + j] = g6;
            g[7 * J + j] = g7;
            g[8 * J + j] = g8;
            const double wp = u ? wt : 0.0;
            const double un = 1.0 / (1.0 + (a * a + b * b));
            xs0[j] = a;
            xs1[j] = b;
            use[j] = u ? 1.0 : 0.0;
            unit[j] = u ? un : 0.0;
            crel[j] = wp * wp * (u ? un : 0.0);
            nu[j] += u ? 1.0 : 0.0;
        }
    }
}

/* s (NG, J) = sum_v c[v] g[v] over every view, in view order (the matrix product's sum). */
static void gram_sum(const tri_ws *w, const double *restrict c, double *restrict s)
{
    const int64_t V = w->V, J = w->J;
    for (int64_t q = 0; q < NG * J; q++) {
        s[q] = 0.0;
    }
    for (int64_t v = 0; v < V; v++) {
        const double *restrict cv = c + v * J;
        const double *restrict g = w->g + v * NG * J;
        for (int e = 0; e < NG; e++) {
            for (int64_t j = 0; j < J; j++) {
                s[e * J + j] += cv[j] * g[e * J + j];
            }
        }
    }
}

/* triangulation._solve_gram of every column: the least-squares point by Cramer's rule.
 * X (3, J) is NaN (times the adjugate) where not well conditioned; ok (J,) 1 / 0. */
static void solve_gram(int64_t J, const double *restrict s, double *restrict X, double *restrict ok)
{
    for (int64_t j = 0; j < J; j++) {
        const double a = s[j], b = s[J + j], c = s[2 * J + j], r0 = s[3 * J + j];
        const double d = s[4 * J + j], e = s[5 * J + j], r1 = s[6 * J + j];
        const double f = s[7 * J + j], r2 = s[8 * J + j];
        const double A0 = d * f - e * e; /* cofactors of the symmetric [[a b c] [b d e] [c e f]] */
        const double A1 = c * e - b * f;
        const double A2 = b * e - c * d;
        const double A3 = a * f - c * c;
        const double A4 = b * c - a * e;
        const double A5 = a * d - b * b;
        const double det = (a * A0 + b * A1) + c * A2;
        const double tr = (a + d) + f;
        const int good = FINITE(det) & (det > DET_EPS * tr * tr * tr);
        const double inv = -1.0 / (good ? det : 1.0);
        const double neg_inv = good ? inv : NAN;
        X[j] = ((A0 * r0 + A1 * r1) + A2 * r2) * neg_inv;
        X[J + j] = ((A1 * r0 + A3 * r1) + A4 * r2) * neg_inv;
        X[2 * J + j] = ((A2 * r0 + A4 * r1) + A5 * r2) * neg_inv;
        ok[j] = good ? 1.0 : 0.0;
    }
}

/* Metric reprojection errors (triangulation._fit_errors, metric) of the points X (3, J) in
 * every view: the normalised offset times the depth, inf behind a camera or where not finite
 * (any value for unusable views: never read). */
static void view_errors(const tri_ws *w, const double *P, const double *restrict X, double *restrict err)
{
    const int64_t V = w->V, J = w->J;
    for (int64_t v = 0; v < V; v++) {
        const double *p = P + 12 * v;
        const double p00 = p[0], p01 = p[1], p02 = p[2], p03 = p[3];
        const double p10 = p[4], p11 = p[5], p12 = p[6], p13 = p[7];
        const double p20 = p[8], p21 = p[9], p22 = p[10], p23 = p[11];
        const double *restrict xs0 = w->xs0 + v * J, *restrict xs1 = w->xs1 + v * J;
        double *restrict ev = err + v * J;
        for (int64_t j = 0; j < J; j++) {
            const double X0 = X[j], X1 = X[J + j], X2 = X[2 * J + j];
            const double c0 = ((X0 * p00 + X1 * p01) + X2 * p02) + p03;
            const double c1 = ((X0 * p10 + X1 * p11) + X2 * p12) + p13;
            const double depth = ((X0 * p20 + X1 * p21) + X2 * p22) + p23;
            const int front = depth > FRONT_EPS;
            const double div = front ? depth : 1.0;
            const double d0 = c0 / div - xs0[j];
            const double d1 = c1 / div - xs1[j];
            const double e = sqrt(d0 * d0 + d1 * d1) * depth;
            const double ef = FINITE(e) ? e : INFINITY; /* (two selects: these vectorise) */
            ev[j] = front ? ef : INFINITY;
        }
    }
}

/* MSAC costs sum_v min(e_v, T)^2 over the usable views (numpy's summation order); inf where
 * the hypothesis is not ok. */
static void msac_cost(tri_ws *w, const double *restrict err, const double *restrict ok, double *restrict cost)
{
    const int64_t V = w->V, J = w->J;
    const double thr = w->thr;
    double *restrict terms = w->terms;
    const double *restrict use = w->use;
    for (int64_t q = 0; q < V * J; q++) {
        const double m = err[q] < thr ? err[q] : thr;
        terms[q] = use[q] > 0.0 ? m * m : 0.0;
    }
    col_sums(terms, V, J, w->terms + V * J, cost);
    for (int64_t j = 0; j < J; j++) {
        cost[j] = ok[j] > 0.0 ? cost[j] : INFINITY;
    }
}

/* The robust fit of one person's J joints seen by V views (P: (V, 12) [R | t]); see gram_prep
 * for x, conf and mask. Writes X_out (J, 3) and valid (J,) 1 / 0 (X_out undefined where 0). */
static void robust_person(tri_ws *w, const double *P, const double *x, const double *conf, const uint8_t *mask,
                          double *X_out, uint8_t *valid)
{
    const int64_t V = w->V, J = w->J, npairs = w->npairs;
    const double thr = w->thr;
    gram_prep(w, P, x, conf, mask);
    double *restrict best_cost = w->best_cost, *restrict best = w->best, *restrict lt = w->lt;
    for (int64_t j = 0; j < J; j++) {
        best_cost[j] = INFINITY;
        best[j] = 0.0;
    }

    /* Hypotheses: every view pair (unit weights), then all usable views (relative weights). */
    for (int64_t h = 0; h <= npairs; h++) {
        double *restrict s = w->s, *restrict ok = w->ok;
        if (h < npairs) {
            const int64_t i = w->pi[h], k = w->pk[h];
            const double *restrict ui = w->unit + i * J, *restrict uk = w->unit + k * J;
            const double *restrict usi = w->use + i * J, *restrict usk = w->use + k * J;
            double any = 0.0;
            for (int64_t j = 0; j < J; j++) {
                any += usi[j] * usk[j];
            }
            if (any == 0.0) {
                continue; /* no joint has both views */
            }
            /* The other views add 0, except where their Gram entries are not finite (a usable
             * point beyond ~1e154): the numpy sum is NaN there, this one is not, but such a joint
             * ends invalid either way (its refit below sums every view: NaN). */
            const double *restrict gi = w->g + i * NG * J, *restrict gk = w->g + k * NG * J;
            for (int e = 0; e < NG; e++) {
                for (int64_t j = 0; j < J; j++) {
                    s[e * J + j] = ui[j] * gi[e * J + j] + uk[j] * gk[e * J + j];
                }
            }
            solve_gram(J, s, w->X, ok);
            for (int64_t j = 0; j < J; j++) {
                ok[j] = (ok[j] > 0.0 && usi[j] > 0.0 && usk[j] > 0.0) ? 1.0 : 0.0;
            }
        } else {
            double any = 0.0;
            for (int64_t j = 0; j < J; j++) {
                any += w->n_usable[j] >= 3.0 ? 1.0 : 0.0;
            }
            if (any == 0.0) {
                continue;
            }
            gram_sum(w, w->crel, s);
            solve_gram(J, s, w->X, ok);
            for (int64_t j = 0; j < J; j++) {
                ok[j] = (ok[j] > 0.0 && w->n_usable[j] >= 3.0) ? 1.0 : 0.0;
            }
        }
        view_errors(w, P, w->X, w->err);
        msac_cost(w, w->err, ok, w->cost);
        const double hd = (double)h;
        for (int64_t j = 0; j < J; j++) { /* strict: the first minimum wins, as np.argmin */
            const int better = w->cost[j] < best_cost[j];
            lt[j] = better ? 1.0 : 0.0;
            best_cost[j] = better ? w->cost[j] : best_cost[j];
            best[j] = better ? hd : best[j];
        }
        for (int64_t v = 0; v < V; v++) {
            double *restrict eb = w->err_best + v * J;
            const double *restrict ev = w->err + v * J;
            for (int64_t j = 0; j < J; j++) {
                eb[j] = lt[j] > 0.0 ? ev[j] : eb[j];
            }
        }
    }

    /* Inliers of the winning hypothesis; too few: its own views. None without a hypothesis. */
    for (int64_t j = 0; j < J; j++) {
        const int has_hyp = FINITE(best_cost[j]);
        int64_t n = 0;
        for (int64_t v = 0; v < V; v++) {
            const int in = has_hyp && w->use[v * J + j] > 0.0 && w->err_best[v * J + j] < thr;
            w->inl[v * J + j] = in ? 1.0 : 0.0;
            n += in;
        }
        if (has_hyp && n < w->min_views) {
            const int64_t hb = (int64_t)best[j];
            for (int64_t v = 0; v < V; v++) {
                const int own = hb < npairs ? (v == w->pi[hb] || v == w->pk[hb]) : 1;
                w->inl[v * J + j] = (own && w->use[v * J + j] > 0.0) ? 1.0 : 0.0;
            }
        }
    }

    /* Refit on the inliers, re-select them with the refitted point, refit once more. */
    for (int64_t q = 0; q < V * J; q++) {
        w->c[q] = w->inl[q] > 0.0 ? w->crel[q] : 0.0;
    }
    gram_sum(w, w->c, w->s);
    solve_gram(J, w->s, w->Xr, w->ok);
    for (int64_t q = 0; q < 3 * J; q++) {
        w->Xf[q] = FINITE(w->Xr[q]) ? w->Xr[q] : 0.0;
    }
    view_errors(w, P, w->Xf, w->err);
    int any_differs = 0;
    for (int64_t j = 0; j < J; j++) {
        const int has_hyp = FINITE(best_cost[j]);
        int64_t n = 0;
        for (int64_t v = 0; v < V; v++) {
            const int in = has_hyp && w->use[v * J + j] > 0.0 && w->err[v * J + j] < thr;
            w->again[v * J + j] = in ? 1.0 : 0.0;
            n += in;
        }
        int differs = 0;
        if (n >= w->min_views) {
            for (int64_t v = 0; v < V; v++) {
                differs |= w->again[v * J + j] != w->inl[v * J + j];
            }
        }
        lt[j] = differs ? 1.0 : 0.0;
        any_differs |= differs;
    }
    if (any_differs) {
        for (int64_t v = 0; v < V; v++) {
            for (int64_t j = 0; j < J; j++) {
                const int64_t q = v * J + j;
                w->inl[q] = lt[j] > 0.0 ? w->again[q] : w->inl[q];
                w->c[q] = w->inl[q] > 0.0 ? w->crel[q] : 0.0;
            }
        }
        gram_sum(w, w->c, w->s);
        solve_gram(J, w->s, w->X, w->ok);
        for (int k = 0; k < 3; k++) {
            for (int64_t j = 0; j < J; j++) {
                w->Xr[k * J + j] = lt[j] > 0.0 ? w->X[k * J + j] : w->Xr[k * J + j];
            }
        }
    }

    /* Valid: enough inliers, a finite point in front of every inlier view. */
    for (int64_t j = 0; j < J; j++) {
        const double X0 = w->Xr[j], X1 = w->Xr[J + j], X2 = w->Xr[2 * J + j];
        int ok = FINITE(X0) && FINITE(X1) && FINITE(X2);
        int64_t n = 0;
        for (int64_t v = 0; v < V && ok; v++) {
            if (w->inl[v * J + j] > 0.0) {
                const double *p = P + 12 * v;
                const double depth = ((X0 * p[8] + X1 * p[9]) + X2 * p[10]) + p[11];
                ok = depth > 0;
                n++;
            }
        }
        valid[j] = (uint8_t)(ok && n >= w->min_views);
        X_out[3 * j] = X0;
        X_out[3 * j + 1] = X1;
        X_out[3 * j + 2] = X2;
    }
}

/* asinh of every value of a (in place): fdlibm's log (e_log.c: Lg1-Lg7, ln2 split) on
 * 1 + y, y = |x| + x^2 / (1 + sqrt(1 + x^2)) (glibc's s_asinh.c argument), with the rounding
 * error of 1 + y added back (log1p), written without branches so that the loop vectorises
 * (libm's asinh is a call per value). Within 2 ulp of the exact value like libm's (identical
 * float32 roundings on 2e7 random values; test/native checks it against numpy). */
#define LN2_HI 6.93147180369123816490e-01
#define LN2_LO 1.90821492927058770002e-10
#define LG1 6.666666666666735130e-01
#define LG2 3.999999999940941908e-01
#define LG3 2.857142874366239149e-01
#define LG4 2.222219843214978396e-01
#define LG5 1.818357216161805012e-01
#define LG6 1.531383769920937332e-01
#define LG7 1.479819860511658591e-01
#define SQRT2 1.41421356237309504880

static double bits_to_double(uint64_t u)
{
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

static uint64_t double_to_bits(double d)
{
    uint64_t u;
    memcpy(&u, &d, sizeof u);
    return u;
}

static void asinh_array(double *restrict a, int64_t n)
{
    for (int64_t i = 0; i < n; i++) {
        const double x = a[i];
        const double ax = fabs(x);
        const int big = ax > 0x1p28; /* asinh = log(2 |x|): 1 + y would overflow */
        const double t = ax * ax;
        const double y = ax + t / (1.0 + sqrt(1.0 + t));
        const double z = big ? ax : 1.0 + y;
        const double corr = big ? 0.0 : (y - (z - 1.0)) / z; /* log1p(y) = log(z) + corr */
        /* z = 2^k m with m in [sqrt(1/2), sqrt(2)) */
        const uint64_t bits = double_to_bits(z);
        const double e = bits_to_double((bits >> 52) | 0x4330000000000000ULL) - 0x1p52;
        const double m0 = bits_to_double((bits & 0x000fffffffffffffULL) | 0x3ff0000000000000ULL);
        const int hi = m0 > SQRT2;
        const double m = hi ? 0.5 * m0 : m0;
        const double k = (e - 1023.0) + ((hi ? 1.0 : 0.0) + (big ? 1.0 : 0.0));
        const double f = m - 1.0;
        const double s = f / (2.0 + f);
        const double s2 = s * s, s4 = s2 * s2;
        const double t1 = s4 * (LG2 + s4 * (LG4 + s4 * LG6));
        const double t2 = s2 * (LG1 + s4 * (LG3 + s4 * (LG5 + s4 * LG7)));
        const double R = t2 + t1;
        const double hfsq = 0.5 * f * f;
        const double r = k * LN2_HI - ((hfsq - (s * (hfsq + R) + (k * LN2_LO + corr))) - f);
        const double small = ax < 0x1p-28 ? ax : r; /* asinh(x) = x to rounding */
        const double res = FINITE(ax) ? small : ax;  /* inf, NaN */
        a[i] = copysign(res, x);
    }
}

/* ------------------------------------------------------------------------------------------- */
/* Features of one person (features.build_inputs after the triangulation)                   */

typedef struct {
    int64_t B, V, J;
    const double *dirs, *origins, *conf;
    const uint8_t *mask;
    double position_scale, ray_offset_scale;
    float *feats, *init_joints, *init_state;
    uint8_t *observed;
    double *o;     /* scratch (V, 3) */
    double *arg;   /* scratch (V, J, 3) asinh arguments */
    double *inits; /* scratch (J, 3) starting estimates */
} feat_ctx;

/* Centre-dependent outputs of person b: ray_features, init_joints, init_state, observed.
 * tri_valid (J,) and tri (J, 3) the robust triangulation (read where valid). */
static void person_features(const feat_ctx *f, int64_t b, const double centre[3], const uint8_t *tri_valid,
                            const double *tri)
{
    const int64_t V = f->V, J = f->J;
    const double ps = f->position_scale;
    double *o = f->o;
    for (int64_t v = 0; v < V; v++) {
        for (int k = 0; k < 3; k++) {
            o[3 * v + k] = (f->origins[(b * V + v) * 3 + k] - centre[k]) / ps;
        }
    }
    for (int64_t j = 0; j < J; j++) {
        int observed = 0;
        for (int64_t v = 0; v < V; v++) {
            observed |= f->mask[(b * V + v) * J + j] != 0;
        }
        const int tv = tri_valid[j] != 0;
        const int single = observed && !tv;
        double *init = f->inits + 3 * j;
        init[0] = init[1] = init[2] = 0.0;
        if (tv) {
            for (int k = 0; k < 3; k++) {
                init[k] = (tri[3 * j + k] - centre[k]) / ps;
            }
        } else if (single) {
            /* Single-ray guess: the point of the most confident ray nearest to the centre
             * (np.argmax: first maximum, a NaN wins). */
            int64_t best = 0;
            double best_c = 0.0;
            for (int64_t v = 0; v < V; v++) {
                const int64_t q = (b * V + v) * J + j;
                const double c = f->mask[q] ? f->conf[q] : 0.0;
                if (isnan(c)) {
                    best = v;
                    break;
                }
                if (v == 0 || c > best_c) {
                    best = v;
                    best_c = c;
                }
            }
            const int64_t q = (b * V + best) * J + j;
            double d[3];
            for (int k = 0; k < 3; k++) {
                d[k] = f->mask[q] ? nan_to_num(f->dirs[q * 3 + k]) : 0.0;
            }
            const double *ob = o + 3 * best;
            const double along = ((0.0 + ob[0] * d[0]) + ob[1] * d[1]) + ob[2] * d[2];
            for (int k = 0; k < 3; k++) {
                init[k] = ob[k] - along * d[k];
            }
        }
        float *ij = f->init_joints + (b * J + j) * 3;
        for (int k = 0; k < 3; k++) {
            ij[k] = (float)init[k];
        }
        f->init_state[(b * J + j) * 2] = (float)tv;
        f->init_state[(b * J + j) * 2 + 1] = (float)single;
        f->observed[b * J + j] = (uint8_t)observed;

        for (int64_t v = 0; v < V; v++) {
            const int64_t q = (b * V + v) * J + j;
            float *ft = f->feats + q * 14;
            double *arg = f->arg + (v * J + j) * 3;
            if (!f->mask[q]) {
                for (int k = 0; k < 14; k++) {
                    ft[k] = 0.0f;
                }
                arg[0] = arg[1] = arg[2] = 0.0;
                continue;
            }
            const double dx = nan_to_num(f->dirs[q * 3]);
            const double dy = nan_to_num(f->dirs[q * 3 + 1]);
            const double dz = nan_to_num(f->dirs[q * 3 + 2]);
            const double ox = o[3 * v], oy = o[3 * v + 1], oz = o[3 * v + 2];
            ft[0] = (float)dx;
            ft[1] = (float)dy;
            ft[2] = (float)dz;
            ft[3] = (float)ox;
            ft[4] = (float)oy;
            ft[5] = (float)oz;
            ft[6] = (float)(oy * dz - oz * dy); /* Plücker moment o x d */
            ft[7] = (float)(oz * dx - ox * dz);
            ft[8] = (float)(ox * dy - oy * dx);
            const double along = ((0.0 + (init[0] - ox) * dx) + (init[1] - oy) * dy) + (init[2] - oz) * dz;
            arg[0] = ((ox + along * dx) - init[0]) * f->ray_offset_scale; /* offset of the foot */
            arg[1] = ((oy + along * dy) - init[1]) * f->ray_offset_scale;
            arg[2] = ((oz + along * dz) - init[2]) * f->ray_offset_scale;
            ft[12] = (float)along;
            ft[13] = (float)tv;
        }
    }
    asinh_array(f->arg, 3 * V * J);
    for (int64_t v = 0; v < V; v++) {
        for (int64_t j = 0; j < J; j++) {
            const int64_t q = (b * V + v) * J + j;
            if (f->mask[q]) {
                const double *arg = f->arg + (v * J + j) * 3;
                float *ft = f->feats + q * 14;
                ft[9] = (float)arg[0];
                ft[10] = (float)arg[1];
                ft[11] = (float)arg[2];
            }
        }
    }
}

/* ------------------------------------------------------------------------------------------- */
/* Exported API                                                                                */

RUMPL_API int64_t rumpl_lift_prep_abi(void)
{
    return RUMPL_LIFT_PREP_ABI;
}

/* asinh in place of n values, as the ray features compute it (exported for the tests). */
RUMPL_API void rumpl_lift_prep_asinh(double *values, int64_t n)
{
    asinh_array(values, n);
}

/* The outputs live in one caller-allocated buffer, in this order, each starting on a 64-byte
 * boundary: ray_features (B,V,J,14) f32, confidence (B,V,J) f32, init_joints (B,J,3) f32,
 * init_state (B,J,2) f32, centre_world (B,3) f64, triangulated_world (B,J,3) f64,
 * observed (B,J) u8, needs_centre (B,) u8. */
#define N_OUT 8

typedef struct {
    float *ray_features, *confidence, *init_joints, *init_state;
    double *centre_world, *triangulated_world;
    uint8_t *observed, *needs_centre;
} outputs;

/* Byte offsets of the outputs (offsets[N_OUT]); returns the buffer size in bytes. */
RUMPL_API int64_t rumpl_lift_prep_layout(int64_t B, int64_t V, int64_t J, int64_t *offsets)
{
    const int64_t bytes[N_OUT] = {B * V * J * 14 * 4, B * V * J * 4, B * J * 3 * 4, B * J * 2 * 4,
                                  B * 3 * 8,          B * J * 3 * 8, B * J,         B};
    int64_t total = 0;
    for (int i = 0; i < N_OUT; i++) {
        offsets[i] = total;
        total += (bytes[i] + 63) / 64 * 64;
    }
    return total;
}

static outputs output_views(int64_t B, int64_t V, int64_t J, void *buffer)
{
    int64_t off[N_OUT];
    rumpl_lift_prep_layout(B, V, J, off);
    char *base = (char *)buffer;
    outputs o = {(float *)(base + off[0]),  (float *)(base + off[1]),  (float *)(base + off[2]),
                 (float *)(base + off[3]),  (double *)(base + off[4]), (double *)(base + off[5]),
                 (uint8_t *)(base + off[6]), (uint8_t *)(base + off[7])};
    return o;
}

/* The whole default build_inputs (see the file comment for the arrays; outputs: one buffer,
 * rumpl_lift_prep_layout).
 *   conf_threshold: usable views need at least this confidence (> 0);
 *   reproj_threshold_m: metric inlier gate (> 0); min_views: at least 2;
 *   position_scale_m: positions are divided by it; ray_offset_scale: position_scale_m / offset_scale_m.
 * Returns the number of persons marked in needs_centre (>= 0), RUMPL_ERR_ARGS for bad
 * arguments, RUMPL_ERR_PROJECTION where a projection matrix is not finite (the caller then
 * uses the numpy code) or RUMPL_ERR_MEMORY. */
RUMPL_API int64_t rumpl_lift_prep(int64_t B, int64_t V, int64_t J, const double *ray_dirs, const double *cam_centres,
                                  const double *confidence, const uint8_t *joint_mask, const double *points_norm,
                                  const double *projections, double conf_threshold, double reproj_threshold_m,
                                  int64_t min_views, double position_scale_m, double ray_offset_scale, void *out)
{
    if (B < 1 || V < 1 || J < 1 || V > 4096 || !(conf_threshold > 0) || !(reproj_threshold_m > 0) ||
        min_views < 2) {
        return RUMPL_ERR_ARGS;
    }
    for (int64_t i = 0; i < B * V * 12; i++) {
        if (!isfinite(projections[i])) {
            return RUMPL_ERR_PROJECTION;
        }
    }
    const outputs out_ = output_views(B, V, J, out);
    float *ray_features = out_.ray_features, *confidence_out = out_.confidence;
    float *init_joints = out_.init_joints, *init_state = out_.init_state;
    double *centre_world = out_.centre_world, *triangulated_world = out_.triangulated_world;
    uint8_t *observed = out_.observed, *needs_centre = out_.needs_centre;
    const int64_t npairs = V * (V - 1) / 2;
    /* Scratch: 11 (V, J) arrays, the Gram entries (V, NG, J), NG + 15 (J,) rows, 8 J partial
     * sums (or V for the column sums of more than 128 views), and the person's joints. */
    const int64_t r8 = 8 * J > V ? 8 * J : V;
    const size_t n_dbl = (size_t)(11 * V * J + NG * V * J + (NG + 15) * J + r8 + 4 * J + 3 * V + 3 * V * J + 3 * J);
    double *dbl = (double *)malloc(n_dbl * sizeof(double));
    uint8_t *tri_valid = (uint8_t *)malloc((size_t)J);
    int32_t *pairs = (int32_t *)malloc((size_t)(2 * npairs + 1) * sizeof(int32_t));
    if (dbl == NULL || tri_valid == NULL || pairs == NULL) {
        free(dbl);
        free(tri_valid);
        free(pairs);
        return RUMPL_ERR_MEMORY;
    }
    tri_ws w;
    w.V = V;
    w.J = J;
    w.npairs = npairs;
    w.pi = pairs;
    w.pk = pairs + npairs;
    w.conf_thr = conf_threshold;
    w.thr = reproj_threshold_m;
    w.min_views = min_views;
    {
        double *q = dbl;
        double **vj[] = {&w.xs0, &w.xs1, &w.use, &w.unit, &w.crel, &w.c, &w.err, &w.err_best, &w.inl, &w.again};
        for (size_t i = 0; i < sizeof vj / sizeof vj[0]; i++) {
            *vj[i] = q;
            q += V * J;
        }
        w.terms = q; /* (V, J) terms, then the partial sums */
        q += V * J + r8;
        w.g = q;
        q += NG * V * J;
        w.s = q;
        q += NG * J;
        double **rows[] = {&w.X, &w.Xr, &w.Xf};
        for (size_t i = 0; i < 3; i++) {
            *rows[i] = q;
            q += 3 * J;
        }
        w.ok = q;
        q += J;
        w.cost = q;
        q += J;
        w.best_cost = q;
        q += J;
        w.best = q;
        q += J;
        w.n_usable = q;
        q += J;
        w.lt = q;
        q += J;
        if (q != dbl + (n_dbl - (size_t)(4 * J + 3 * V + 3 * V * J + 3 * J))) { /* (layout check) */
            free(dbl);
            free(tri_valid);
            free(pairs);
            return RUMPL_ERR_MEMORY;
        }
    }
    double *X = dbl + (n_dbl - (size_t)(4 * J + 3 * V + 3 * V * J + 3 * J)); /* (J, 3) the person's fits */
    double *wj = X + 3 * J;                                                   /* (J,) recentring weights */
    double *o = wj + J;                                                       /* (V, 3) */
    double *arg = o + 3 * V;                                                  /* (V, J, 3) */
    double *inits = arg + 3 * V * J;                                          /* (J, 3) */
    double *tri = X;                                      /* (J, 3) triangulated, 0 where invalid */
    {
        int64_t h = 0;
        for (int32_t i = 0; i < (int32_t)V; i++) {
            for (int32_t k = i + 1; k < (int32_t)V; k++) {
                pairs[h] = i;
                pairs[npairs + h] = k;
                h++;
            }
        }
    }
    feat_ctx f = {B, V, J, ray_dirs, cam_centres, confidence, joint_mask, position_scale_m, ray_offset_scale,
                  ray_features, init_joints, init_state, observed, o, arg, inits};

    int64_t n_need = 0;
    for (int64_t b = 0; b < B; b++) {
        const double *P = projections + b * V * 12;
        const int64_t q0 = b * V * J; /* (b, v = 0, j = 0) */
        for (int64_t q = q0; q < q0 + V * J; q++) {
            confidence_out[q] = (float)(joint_mask[q] ? confidence[q] : 0.0);
        }
        robust_person(&w, P, points_norm + q0 * 2, confidence + q0, joint_mask + q0, X, tri_valid);
        for (int64_t j = 0; j < J; j++) {
            const int valid = tri_valid[j];
            double *tw = triangulated_world + (b * J + j) * 3;
            for (int k = 0; k < 3; k++) {
                tw[k] = valid ? X[3 * j + k] : NAN;
                tri[3 * j + k] = valid ? X[3 * j + k] : 0.0;
            }
            /* Recentring weight: the joint's least view confidence (NaN propagates, then 0). */
            double cmin = INFINITY;
            for (int64_t v = 0; v < V; v++) {
                const int64_t q = q0 + v * J + j;
                if (!joint_mask[q]) {
                    continue;
                }
                const double c = confidence[q];
                if (isnan(c)) {
                    cmin = c;
                    break;
                }
                if (c < cmin) {
                    cmin = c;
                }
            }
            if (!isfinite(cmin)) {
                cmin = 0.0;
            }
            wj[j] = valid ? cmin + 1e-6 : 0.0;
        }
        const double wsum = np_sum(wj, J);
        const double den = (isnan(wsum) || wsum > 1e-12) ? wsum : 1e-12;
        double *centre = centre_world + b * 3;
        for (int k = 0; k < 3; k++) {
            double acc = 0.0;
            for (int64_t j = 0; j < J; j++) {
                acc += wj[j] * tri[3 * j + k];
            }
            centre[k] = acc / den;
        }
        if (wsum <= 0) {
            needs_centre[b] = 1;
            n_need++;
            continue;
        }
        needs_centre[b] = 0;
        for (int k = 0; k < 3; k++) {
            centre[k] = nan_to_num(centre[k]);
        }
        person_features(&f, b, centre, tri_valid, tri);
    }
    free(dbl);
    free(tri_valid);
    free(pairs);
    return n_need;
}

/* Centre-dependent outputs (ray_features, init_joints, init_state, observed) of the persons
 * marked in needs_centre, from their centre_world rows (finite, set by the caller) and their
 * triangulated_world rows (NaN where not triangulated), all in the output buffer of
 * rumpl_lift_prep. Returns 0 or a negative error. */
RUMPL_API int64_t rumpl_lift_features(int64_t B, int64_t V, int64_t J, const double *ray_dirs,
                                      const double *cam_centres, const double *confidence,
                                      const uint8_t *joint_mask, double position_scale_m, double ray_offset_scale,
                                      void *out)
{
    if (B < 1 || V < 1 || J < 1) {
        return RUMPL_ERR_ARGS;
    }
    const outputs o_ = output_views(B, V, J, out);
    double *o = (double *)malloc((size_t)(3 * V + 3 * J + 3 * V * J + 3 * J) * sizeof(double));
    uint8_t *tri_valid = (uint8_t *)malloc((size_t)J);
    if (o == NULL || tri_valid == NULL) {
        free(o);
        free(tri_valid);
        return RUMPL_ERR_MEMORY;
    }
    double *tri = o + 3 * V;
    double *arg = tri + 3 * J;
    feat_ctx f = {B, V, J, ray_dirs, cam_centres, confidence, joint_mask, position_scale_m, ray_offset_scale,
                  o_.ray_features, o_.init_joints, o_.init_state, o_.observed, o, arg, arg + 3 * V * J};
    for (int64_t b = 0; b < B; b++) {
        if (!o_.needs_centre[b]) {
            continue;
        }
        for (int64_t j = 0; j < J; j++) {
            const double *tw = o_.triangulated_world + (b * J + j) * 3;
            const int valid = isfinite(tw[0]) && isfinite(tw[1]) && isfinite(tw[2]);
            tri_valid[j] = (uint8_t)valid;
            for (int k = 0; k < 3; k++) {
                tri[3 * j + k] = valid ? tw[k] : 0.0;
            }
        }
        person_features(&f, b, o_.centre_world + 3 * b, tri_valid, tri);
    }
    free(o);
    free(tri_valid);
    return 0;
}

/* ------------------------------------------------------------------------------------------- */
/* Empty Python module: lets setuptools build this file as an extension (loaded with ctypes). */

static struct PyModuleDef lift_prep_module = {
    PyModuleDef_HEAD_INIT, "_lift_prep",
    "C kernel of rumpl_ros.model.features.build_inputs; load it with ctypes (rumpl_ros.native).", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__lift_prep(void)
{
    return PyModule_Create(&lift_prep_module);
}
