/*
 * undistort.c - rumpl_ros.geometry.projection.pixels_to_normalized_many for the pinhole
 * (no distortion), plumb_bob and rational_polynomial cameras in one C99 call (through ctypes).
 *
 * Per point of camera c (raw pixel u, v):
 *   1. the distorted normalised target from the intrinsics, skew included:
 *        ty = (v - cy) / fy,  tx = ((u - cx) - skew * ty) / fx;
 *   2. cameras without distortion: the target is the point;
 *   3. otherwise OpenCV's iterative undistortion (cv::undistortPoints of OpenCV 5, the version
 *      requirements.txt pins, with an identity camera matrix, criteria COUNT | EPS, 50
 *      iterations, 1e-12: the same damped fixed-point iteration, the same operations in the same
 *      order, the same stop tests and the same "icdist < 0" bail-out, so the estimate is
 *      OpenCV's to the last bit where both are compiled without FMA);
 *   4. the re-distortion check of projection._refine_undistorted: the point is kept where
 *      |distort(xy) - t| < tol in both coordinates (tol = UNDISTORT_TOL_PX / max(fx, fy));
 *   5. points failing it get the 30 damped Newton steps of _refine_undistorted (central
 *      differences with h = 1e-7 max(1, |z|), steps clipped to 0.25 (1 + |z|)), starting from
 *      the estimate (its non-finite coordinates replaced by the target's), and are kept where
 *      they then pass the check, NaN otherwise (no solution: beyond the fold of a strong
 *      barrel distortion);
 *   6. NaN (or inf) pixels give NaN.
 * distort() is projection.distort_normalized's formula, operation by operation.
 *
 * Cameras of kind SKIP (equidistant / fisheye) are left untouched: the caller fills them.
 *
 * Per-camera parameters, RUMPL_UNDISTORT_PARAMS doubles each:
 *   [0] kind (0 pinhole, 1 plumb_bob, 2 rational_polynomial, -1 skip), [1] fx, [2] fy, [3] cx,
 *   [4] cy, [5] skew, [6] tol, [7..14] k1 k2 p1 p2 k3 k4 k5 k6 (OpenCV order), [15] unused.
 *
 * Plain C99 and libm; the Python C API is used only for the empty module init that lets
 * setuptools build this file as an extension. Build without -ffast-math (NaN / inf must behave
 * as in numpy) and without FP contraction (no FMA: the results follow numpy's and OpenCV's
 * roundings), see setup.py.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <float.h>
#include <math.h>
#include <stdint.h>

#if defined(_WIN32)
#define RUMPL_API __declspec(dllexport)
#else
#define RUMPL_API __attribute__((visibility("default")))
#endif

/* Bump whenever an exported signature or its meaning changes (checked by the loader). */
#define RUMPL_UNDISTORT_ABI 1
#define RUMPL_UNDISTORT_PARAMS 16

#define KIND_SKIP (-1)
#define KIND_PINHOLE 0
#define KIND_PLUMB_BOB 1
#define KIND_RATIONAL 2

/* OpenCV's termination criteria of the iterative undistortion (projection._opencv_undistort). */
#define CV_MAX_COUNT 50
#define CV_EPS 1e-12
/* _refine_undistorted: Newton iterations, central-difference step, step limit. */
#define NEWTON_ITERS 30

/* projection.distort_normalized for plumb_bob (rational = 0) and rational_polynomial;
 * k = k1 k2 p1 p2 k3 k4 k5 k6. */
static inline void distort(const double *k, int rational, double x, double y, double *xd, double *yd)
{
    double r2 = x * x + y * y;
    double radial = 1 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]));
    if (rational) {
        radial = radial / (1 + r2 * (k[5] + r2 * (k[6] + r2 * k[7])));
    }
    *xd = x * radial + 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x);
    *yd = y * radial + k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y;
}

/* cv::undistortPoints' iteration (OpenCV 5, modules/geometry/src/pinhole.cpp,
 * undistortPointsInternal: the damped fixed-point iteration, alpha halved and the step rejected
 * where the reprojection error grows, stop after 50 iterations or at an error under 1e-12, give the
 * distorted point back where icdist < 0) for a distorted normalised point (u, v), identity camera
 * matrix, no R / P, no tilt and no thin prism (their terms add exact zeros). The same operations
 * in the same order: OpenCV's bits. (A branch-free version over 2, 4 or 8 points at once, to
 * overlap their division / square-root chains, was slower: the points need different numbers of
 * iterations.) */
static inline void opencv_fixed_point(const double *k, double u, double v, double *xo, double *yo)
{
    double x = u, y = v;
    const double x0 = u, y0 = v;
    double error = DBL_MAX, prev_error = DBL_MAX;
    double alpha = 1.;
    for (int j = 0;; j++) {
        if (j >= CV_MAX_COUNT) {
            break;
        }
        if (error < CV_EPS) {
            break;
        }
        double r2 = x * x + y * y;
        double icdist = (1 + ((k[7] * r2 + k[6]) * r2 + k[5]) * r2) / (1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2);
        if (icdist < 0) { /* OpenCV gives the distorted point back */
            x = u;
            y = v;
            break;
        }
        double delta_x = 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x);
        double delta_y = k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y;
        double new_x = (1. - alpha) * x + alpha * (x0 - delta_x) * icdist;
        double new_y = (1. - alpha) * y + alpha * (y0 - delta_y) * icdist;

        r2 = new_x * new_x + new_y * new_y;
        double r4 = r2 * r2;
        double r6 = r4 * r2;
        double a1 = 2 * new_x * new_y;
        double a2 = r2 + 2 * new_x * new_x;
        double a3 = r2 + 2 * new_y * new_y;
        double cdist = 1 + k[0] * r2 + k[1] * r4 + k[4] * r6;
        double icdist2 = 1. / (1 + k[5] * r2 + k[6] * r4 + k[7] * r6);
        double xd0 = new_x * cdist * icdist2 + k[2] * a1 + k[3] * a2;
        double yd0 = new_y * cdist * icdist2 + k[2] * a3 + k[3] * a1;
        double ex = xd0 - u, ey = yd0 - v;
        error = sqrt(ex * ex + ey * ey);
        if (error > prev_error) {
            alpha *= .5;
        } else {
            x = new_x;
            y = new_y;
        }
        prev_error = error;
    }
    *xo = x;
    *yo = y;
}

/* The re-distortion check (numpy: max(|distort(z) - t|) < tol, false for NaN). */
static inline int redistorts(const double *k, int rational, double x, double y, double tx, double ty, double tol)
{
    double dx, dy;
    distort(k, rational, x, y, &dx, &dy);
    return fabs(dx - tx) < tol && fabs(dy - ty) < tol;
}

/* _refine_undistorted's damped Newton polish of one point that failed the check; 1 if the result
 * passes the check (then in *xo, *yo), else 0. */
static int newton_polish(const double *k, int rational, double tx, double ty, double tol, double *xo, double *yo)
{
    double zx = isfinite(*xo) ? *xo : tx;
    double zy = isfinite(*yo) ? *yo : ty;
    for (int it = 0; it < NEWTON_ITERS; it++) {
        double f0x, f0y, px, py, mx, my;
        distort(k, rational, zx, zy, &f0x, &f0y);
        f0x = f0x - tx;
        f0y = f0y - ty;
        /* h = 1e-7 * np.maximum(1.0, |z|) (NaN stays NaN) */
        double ax = fabs(zx), ay = fabs(zy);
        double hx = 1e-7 * (isnan(ax) ? ax : (ax > 1.0 ? ax : 1.0));
        double hy = 1e-7 * (isnan(ay) ? ay : (ay > 1.0 ? ay : 1.0));
        /* column 0: z +- [hx, hx * 0] */
        distort(k, rational, zx + hx, zy + hx * 0.0, &px, &py);
        distort(k, rational, zx - hx, zy - hx * 0.0, &mx, &my);
        double a = (px - mx) / (2 * hx), c = (py - my) / (2 * hx);
        /* column 1: z +- [hy * 0, hy] */
        distort(k, rational, zx + hy * 0.0, zy + hy, &px, &py);
        distort(k, rational, zx - hy * 0.0, zy - hy, &mx, &my);
        double b = (px - mx) / (2 * hy), d = (py - my) / (2 * hy);
        double det = a * d - b * c;
        double sx = (d * f0x - b * f0y) / det;
        double sy = (a * f0y - c * f0x) / det;
        double norm = sqrt(sx * sx + sy * sy);
        double limit = 0.25 * (1.0 + sqrt(zx * zx + zy * zy));
        double q = limit / (norm > 0 ? norm : 1.0);
        double scale = isnan(q) ? q : (q < 1.0 ? q : 1.0); /* np.minimum(1.0, q) */
        zx = zx - sx * scale;
        zy = zy - sy * scale;
    }
    if (!redistorts(k, rational, zx, zy, tx, ty, tol)) {
        return 0;
    }
    *xo = zx;
    *yo = zy;
    return 1;
}

RUMPL_API int64_t rumpl_undistort_abi(void)
{
    return RUMPL_UNDISTORT_ABI;
}

RUMPL_API int64_t rumpl_undistort_params(void)
{
    return RUMPL_UNDISTORT_PARAMS;
}

/* pixels_to_normalized_many: pixels (C, M, 2) raw pixels -> out (C, M, 2) undistorted normalised
 * coordinates (NaN where there is none), params (C, RUMPL_UNDISTORT_PARAMS). Rows of SKIP cameras
 * are not written. Returns the number of points that needed the Newton polish (>= 0), or -1 for
 * bad arguments. */
RUMPL_API int64_t rumpl_undistort_many(int64_t n_cams, int64_t m, const double *params, const double *pixels,
                                       double *out)
{
    if (n_cams < 0 || m < 0 || (n_cams > 0 && m > 0 && (!params || !pixels || !out))) {
        return -1;
    }
    int64_t polished = 0;
    for (int64_t c = 0; c < n_cams; c++) {
        const double *p = params + c * RUMPL_UNDISTORT_PARAMS;
        const int kind = (int)p[0];
        if (kind == KIND_SKIP) {
            continue;
        }
        const double fx = p[1], fy = p[2], cx = p[3], cy = p[4], skew = p[5], tol = p[6];
        const double *k = p + 7;
        const int rational = kind == KIND_RATIONAL;
        const double *src = pixels + 2 * c * m;
        double *dst = out + 2 * c * m;
        for (int64_t i = 0; i < m; i++) {
            const double u = src[2 * i], v = src[2 * i + 1];
            if (!isfinite(u) || !isfinite(v)) {
                dst[2 * i] = NAN;
                dst[2 * i + 1] = NAN;
                continue;
            }
            const double ty = (v - cy) / fy;
            const double tx = (u - cx - skew * ty) / fx;
            if (kind == KIND_PINHOLE) {
                dst[2 * i] = tx;
                dst[2 * i + 1] = ty;
                continue;
            }
            double x, y;
            opencv_fixed_point(k, tx, ty, &x, &y);
            if (!redistorts(k, rational, x, y, tx, ty, tol)) {
                polished++;
                if (!newton_polish(k, rational, tx, ty, tol, &x, &y)) {
                    x = NAN;
                    y = NAN;
                }
            }
            dst[2 * i] = x;
            dst[2 * i + 1] = y;
        }
    }
    return polished;
}

/* OpenCV's iteration alone (step 3) on n distorted normalised points (n, 2) with the coefficients
 * k1 k2 p1 p2 k3 k4 k5 k6, for tests against cv2.undistortPoints. */
RUMPL_API void rumpl_undistort_opencv(int64_t n, const double *k, const double *targets, double *out)
{
    for (int64_t i = 0; i < n; i++) {
        opencv_fixed_point(k, targets[2 * i], targets[2 * i + 1], &out[2 * i], &out[2 * i + 1]);
    }
}

/* An empty module: setuptools builds this file as an extension; it is loaded with ctypes. */
static struct PyModuleDef undistort_module = {PyModuleDef_HEAD_INIT, "_undistort", NULL, -1, NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__undistort(void)
{
    return PyModule_Create(&undistort_module);
}
