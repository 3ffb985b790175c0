/* The lifter network (runtime._FastLifter with one VFT block) in one C call, float32.
 *
 * Same function as the TorchScript export of network.RumplLifter (checked against it at
 * load by model.runtime: the Lifter uses this kernel only where it reproduces the export
 * on probe inputs). Inputs and output as RumplLifter.forward, network units (recentred,
 * divided by features.POSITION_SCALE_M); all arrays C-contiguous float32 (the mask: one
 * byte per token, 0 or 1). The pose-prior refiner may read the triangulation geometry
 * (network.triangulation_geometry, computed here in double: see geometry()) and work in
 * the person's horizontal frame (network.yaw_frame: see yaw_frame()).
 *
 * Loaded with ctypes (rumpl_ros/native/network.py). Built by setup.py as the optional
 * extension rumpl_ros.native._lift_net. On x86-64 (gcc, clang) the forward is compiled for
 * AVX-512, AVX2 + FMA + F16C and baseline x86-64, chosen at the first call by the CPU's
 * features (rumpl_lift_net_use_isa says which, or forces one); elsewhere once.
 */
#include <Python.h> /* only for the empty module init at the end */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define RUMPL_LIFT_NET_ABI 5

/* The forward is compiled once per instruction set below (forward_avx512, forward_avx2,
 * forward_base: the same inlined body) and picked once by the CPU's features; gcc's
 * target_clones was not used because its "arch=" clones are picked by CPU model, not by
 * feature. */
#if defined(__GNUC__) && defined(__x86_64__)
#define X86_DISPATCH 1
#endif
#if defined(__GNUC__)
#define INLINE static inline __attribute__((always_inline))
#else
#define INLINE static inline
#endif

/* Weights of one PFT block (all float32, row-major; "_t": transposed, (in, out)). */
enum {
    B_N1W, B_N1B, B_QKV_T, B_QKV_B, B_PROJ_T, B_PROJ_B, B_N2W, B_N2B, B_FC1_T, B_FC1_B, B_FC2_T, B_FC2_B, B_COUNT
};

typedef struct {
    int64_t dim, heads, joints, feats, hidden, pft_depth, split_head, prior_width;
    int64_t prior_geometry; /* the refiner also reads each joint's triangulation geometry (7 values) */
    int64_t prior_half;     /* the refiner's second layer (prior_w2) is stored as binary16 */
    int64_t prior_yaw;      /* the refiner works in the person's horizontal frame (network.yaw_frame) */
    double eps, scale_tri, scale_other, prior_cap;
    double geometry_scale, geometry_ridge; /* network.GEOMETRY_FEATURE_SCALE, GEOMETRY_RIDGE */
    /* token embedding: (F + 1, D) rows [ray features..., confidence], bias (D) */
    const float *embed_t, *embed_b;
    /* (matrices multiplied by gemm, the "_t" ones, are in gemm's panel layout) */
    /* the VFT block reduced to its fusion-token output (runtime._FusionBlock) */
    const float *f_n1_w, *f_n1_b, *f_score_w /* (H, D) */, *f_score_b, *f_self_score, *f_value_t, *f_self_value, *f_row_b,
        *f_proj_t, *f_n2_w, *f_n2_b, *f_fc1_t, *f_fc1_b, *f_fc2_t, *f_fc2_b;
    const float *vft_norm_w, *vft_norm_b;
    const float *init_t, *joint_b; /* (5, D), (J, D) */
    const float *const *pft;       /* pft_depth * B_COUNT pointers */
    const float *pft_norm_w, *pft_norm_b, *head_norm_w, *head_norm_b;
    const float *head_w, *head_b, *head_tri_w, *head_tri_b; /* (J, D, 3), (J, 3) */
    const float *prior_w1, *prior_b1;
    const void *prior_w2; /* float32, or binary16 (half_t) where prior_half */
    const float *prior_b2, *prior_w3, *prior_b3;
} rumpl_net;

int64_t rumpl_lift_net_abi(void) { return RUMPL_LIFT_NET_ABI; }

/* C (M, N) = [C +] A (M, K; row stride lda) . B [+ bias (N)]; C row stride ldc.
 * B (K, N) is packed in panels of NB columns: the panel of columns n0.. is K rows of
 * min(NB, N - n0) floats at B + n0 * K (network.py packs the weights so at load).
 * Blocks of RB rows x NB columns accumulate in registers (a short last block repeats its
 * first row and stores only its own rows); a single row has a loop of its own. */
#define NB 64
#define RB 6
INLINE void gemm(int64_t M, int64_t K, int64_t N, const float *A, int64_t lda, const float *Bp, const float *bias,
                 float *C, int64_t ldc, int accumulate) {
    for (int64_t n0 = 0; n0 < N; n0 += NB) {
        const int64_t nb = N - n0 < NB ? N - n0 : NB;
        const float *B = Bp + n0 * K;
        for (int64_t i = 0; i < M; i += RB) {
            const int64_t rows = M - i < RB ? M - i : RB;
            float c[RB][NB];
            if (rows == 1) {
                const float *a0 = A + i * lda;
                for (int n = 0; n < NB; n++) c[0][n] = 0.0f;
                if (nb == NB) {
                    for (int64_t k = 0; k < K; k++) {
                        const float *b = B + k * NB;
                        const float x = a0[k];
                        for (int n = 0; n < NB; n++) c[0][n] += x * b[n];
                    }
                } else if (nb == NB / 2) {
                    for (int64_t k = 0; k < K; k++) {
                        const float *b = B + k * (NB / 2);
                        const float x = a0[k];
                        for (int n = 0; n < NB / 2; n++) c[0][n] += x * b[n];
                    }
                } else {
                    for (int64_t k = 0; k < K; k++) {
                        const float *b = B + k * nb;
                        const float x = a0[k];
                        for (int64_t n = 0; n < nb; n++) c[0][n] += x * b[n];
                    }
                }
            } else {
                const float *a[RB];
                for (int r = 0; r < RB; r++) a[r] = A + (i + (r < rows ? r : 0)) * lda;
                for (int r = 0; r < RB; r++)
                    for (int n = 0; n < NB; n++) c[r][n] = 0.0f;
                if (nb == NB) {
                    for (int64_t k = 0; k < K; k++) {
                        const float *b = B + k * NB;
                        for (int r = 0; r < RB; r++) {
                            const float x = a[r][k];
                            for (int n = 0; n < NB; n++) c[r][n] += x * b[n];
                        }
                    }
                } else if (nb == NB / 2) { /* (head-sized panels: 32 columns) */
                    for (int64_t k = 0; k < K; k++) {
                        const float *b = B + k * (NB / 2);
                        for (int r = 0; r < RB; r++) {
                            const float x = a[r][k];
                            for (int n = 0; n < NB / 2; n++) c[r][n] += x * b[n];
                        }
                    }
                } else {
                    for (int64_t k = 0; k < K; k++) {
                        const float *b = B + k * nb;
                        for (int r = 0; r < RB; r++) {
                            const float x = a[r][k];
                            for (int64_t n = 0; n < nb; n++) c[r][n] += x * b[n];
                        }
                    }
                }
            }
            for (int64_t r = 0; r < rows; r++) {
                float *o = C + (i + r) * ldc + n0;
                for (int64_t n = 0; n < nb; n++)
                    o[n] = (accumulate ? o[n] : 0.0f) + (bias ? bias[n0 + n] : 0.0f) + c[r][n];
            }
        }
    }
}

/* The refiner's P x P layer from binary16 weights (IEEE half, numpy float16 bits, finite):
 * C (M, N) = A (M, K) . B + bias, B in gemm's panels of NB columns, each K rows of halves.
 * Blocks of up to HR rows of A run through each panel by panel_half (one call per block and
 * panel); the conversion to float32 is the F16C / AVX-512 instruction where the CPU has it, else
 * half_to_float. Half the bytes of float32: at batch 1 this layer waits on memory. */
typedef uint16_t half_t;

/* A finite half as float32: the sign, exponent and mantissa moved to float32's places give the
 * value times 2^-112 (a subnormal half lands on a float32 subnormal of the same digits); the
 * product with 2^112 is exact. */
INLINE float half_to_float(half_t h) {
    union {
        uint32_t i;
        float f;
    } u;
    u.i = ((uint32_t)(h & 0x8000u) << 16) | ((uint32_t)(h & 0x7fffu) << 13);
    return u.f * 0x1p112f;
}

/* acc[r] (nb) = sum_k a[r][k] b[k, :] over one panel of nb columns (row stride nb), for the
 * rows r < rows (at most HR) of A at a (row stride lda); acc rows are NB apart. */
#define HR 4
static void panel_half_base(int64_t K, int64_t nb, int64_t rows, const float *a, int64_t lda, const half_t *b,
                            float *acc) {
    for (int64_t r = 0; r < rows; r++) {
        float *o = acc + r * NB;
        const float *x = a + r * lda;
        for (int64_t n = 0; n < nb; n++) o[n] = 0.0f;
        for (int64_t k = 0; k < K; k++)
            for (int64_t n = 0; n < nb; n++) o[n] += x[k] * half_to_float(b[k * nb + n]);
    }
}

#ifdef X86_DISPATCH
#include <immintrin.h>
/* 16 accumulators: HR rows x 4 vectors of 16 columns; a single row has a loop of its own. */
__attribute__((target("avx512f"))) static void panel_half_avx512(int64_t K, int64_t nb, int64_t rows,
                                                                 const float *a, int64_t lda, const half_t *b,
                                                                 float *acc) {
    (void)nb; /* (always NB: gemm_half gives narrower panels to panel_half_base) */
    if (rows == 1) {
        __m512 c0 = _mm512_setzero_ps(), c1 = c0, c2 = c0, c3 = c0;
        for (int64_t k = 0; k < K; k++, b += NB) {
            const __m512 x = _mm512_set1_ps(a[k]);
            c0 = _mm512_fmadd_ps(x, _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)b)), c0);
            c1 = _mm512_fmadd_ps(x, _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)(b + 16))), c1);
            c2 = _mm512_fmadd_ps(x, _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)(b + 32))), c2);
            c3 = _mm512_fmadd_ps(x, _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)(b + 48))), c3);
        }
        _mm512_storeu_ps(acc, c0), _mm512_storeu_ps(acc + 16, c1), _mm512_storeu_ps(acc + 32, c2);
        _mm512_storeu_ps(acc + 48, c3);
        return;
    }
    const float *x[HR]; /* (a short block repeats its first row; only its own rows are stored) */
    for (int r = 0; r < HR; r++) x[r] = a + (r < rows ? r : 0) * lda;
    __m512 c[HR][4];
    for (int r = 0; r < HR; r++)
        for (int q = 0; q < 4; q++) c[r][q] = _mm512_setzero_ps();
    for (int64_t k = 0; k < K; k++, b += NB) {
        __m512 w[4];
        for (int q = 0; q < 4; q++) w[q] = _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)(b + 16 * q)));
        for (int r = 0; r < HR; r++) {
            const __m512 xr = _mm512_set1_ps(x[r][k]);
            for (int q = 0; q < 4; q++) c[r][q] = _mm512_fmadd_ps(xr, w[q], c[r][q]);
        }
    }
    for (int64_t r = 0; r < rows; r++)
        for (int q = 0; q < 4; q++) _mm512_storeu_ps(acc + r * NB + 16 * q, c[r][q]);
}

/* 8 accumulators: one row at a time (16 vector registers leave no room for a second). */
__attribute__((target("avx2,fma,f16c"))) static void panel_half_avx2(int64_t K, int64_t nb, int64_t rows,
                                                                    const float *a, int64_t lda, const half_t *b,
                                                                    float *acc) {
    (void)nb; /* (always NB, as above) */
    for (int64_t row = 0; row < rows; row++) {
        const float *x = a + row * lda;
        const half_t *p = b;
        __m256 c[8];
        for (int r = 0; r < 8; r++) c[r] = _mm256_setzero_ps();
        for (int64_t k = 0; k < K; k++, p += NB) {
            const __m256 xk = _mm256_set1_ps(x[k]);
            for (int r = 0; r < 8; r++)
                c[r] = _mm256_fmadd_ps(xk, _mm256_cvtph_ps(_mm_loadu_si128((const __m128i *)(p + 8 * r))), c[r]);
        }
        for (int r = 0; r < 8; r++) _mm256_storeu_ps(acc + row * NB + 8 * r, c[r]);
    }
}
#endif

typedef void (*panel_half_fn)(int64_t K, int64_t nb, int64_t rows, const float *a, int64_t lda, const half_t *b,
                              float *acc);

INLINE void gemm_half(panel_half_fn panel, int64_t M, int64_t K, int64_t N, const float *A, int64_t lda,
                      const half_t *Bp, const float *bias, float *C, int64_t ldc) {
    float acc[HR * NB];
    for (int64_t n0 = 0; n0 < N; n0 += NB) {
        const int64_t nb = N - n0 < NB ? N - n0 : NB;
        for (int64_t i = 0; i < M; i += HR) {
            const int64_t rows = M - i < HR ? M - i : HR;
            (nb == NB ? panel : panel_half_base)(K, nb, rows, A + i * lda, lda, Bp + n0 * K, acc);
            for (int64_t r = 0; r < rows; r++)
                for (int64_t n = 0; n < nb; n++)
                    C[(i + r) * ldc + n0 + n] = (bias ? bias[n0 + n] : 0.0f) + acc[r * NB + n];
        }
    }
}

/* LayerNorm of M rows of D: out = (x - mean) / sqrt(var + eps) * w + b (out may be x). */
INLINE void layer_norm(int64_t M, int64_t D, const float *x, const float *w, const float *b, float eps,
                              float *out) {
    for (int64_t i = 0; i < M; i++) {
        const float *r = x + i * D;
        float mean = 0.0f, var = 0.0f;
        for (int64_t d = 0; d < D; d++) mean += r[d];
        mean /= (float)D;
        for (int64_t d = 0; d < D; d++) var += (r[d] - mean) * (r[d] - mean);
        float inv = 1.0f / sqrtf(var / (float)D + eps);
        float *o = out + i * D;
        for (int64_t d = 0; d < D; d++) o[d] = (r[d] - mean) * inv * w[d] + b[d];
    }
}

/* exp(x) for float32, |relative error| < 2e-7 on [-87, 88] (0 below, inf above); branch-free. */
INLINE float exp_f(float x) {
    x = x < -87.0f ? -87.0f : x;
    x = x > 88.0f ? 88.0f : x;
    float n = floorf(x * 1.44269504088896341f + 0.5f);
    float r = x - n * 0.693145751953125f; /* ln 2 split in two for an exact first product */
    r = r - n * 1.428606765330187e-06f;
    /* e^r on |r| <= ln2 / 2: Taylor to degree 7 */
    float p = 1.0f / 5040.0f;
    p = p * r + 1.0f / 720.0f;
    p = p * r + 1.0f / 120.0f;
    p = p * r + 1.0f / 24.0f;
    p = p * r + 1.0f / 6.0f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    union {
        float f;
        int32_t i;
    } s;
    s.i = ((int32_t)n + 127) << 23;
    return p * s.f;
}

/* erf(x), |error| < 2e-7 (Abramowitz & Stegun 7.1.26 with exp_f). */
INLINE float erf_f(float x) {
    float ax = fabsf(x);
    float t = 1.0f / (1.0f + 0.3275911f * ax);
    float poly = ((((1.061405429f * t - 1.453152027f) * t + 1.421413741f) * t - 0.284496736f) * t + 0.254829592f) * t;
    float y = 1.0f - poly * exp_f(-ax * ax);
    return x < 0.0f ? -y : y;
}

/* Exact (erf) GELU in place. */
INLINE void gelu(int64_t n, float *x) {
    for (int64_t i = 0; i < n; i++) x[i] = 0.5f * x[i] * (1.0f + erf_f(x[i] * 0.70710678118654752f));
}

/* One token set of J rows through the MLP half of a block: x += fc2(gelu(fc1(LN(x)))). */
INLINE void mlp_residual(int64_t J, int64_t D, int64_t Hd, float *x, const float *n2w, const float *n2b,
                         const float *fc1_t, const float *fc1_b, const float *fc2_t, const float *fc2_b, float eps,
                         float *ln, float *hid) {
    layer_norm(J, D, x, n2w, n2b, eps, ln);
    gemm(J, D, Hd, ln, D, fc1_t, fc1_b, hid, Hd, 0);
    gelu(J * Hd, hid);
    gemm(J, Hd, D, hid, Hd, fc2_t, fc2_b, x, D, 1);
}

/* Softmax of n scores in place (max-subtracted). */
INLINE void softmax(int64_t n, float *s) {
    float m = s[0];
    for (int64_t i = 1; i < n; i++) m = s[i] > m ? s[i] : m;
    float sum = 0.0f;
    for (int64_t i = 0; i < n; i++) {
        s[i] = exp_f(s[i] - m);
        sum += s[i];
    }
    float inv = 1.0f / sum;
    for (int64_t i = 0; i < n; i++) s[i] *= inv;
}

/* sign(c) log1p(|c|) */
INLINE double signed_log1p(double c) { return c < 0.0 ? -log1p(-c) : log1p(c); }

/* network.YAW_MIN_ACROSS: the shortest across-body vector that sets the refiner's frame */
#define YAW_MIN_ACROSS 0.000625f

/* network.yaw_frame of one person: (cos, sin) of the rotation about z that turns its
 * across-body vector (left minus right hip plus left minus right shoulder, horizontal part,
 * pairs both triangulated) to +y; (1, 0) where it is shorter than YAW_MIN_ACROSS.
 * ij (J, 3) start, is (J, 2) state; COCO order (hips 11, 12; shoulders 5, 6). */
INLINE void yaw_frame(const float *ij, const float *is, float *cs) {
    const float th = is[11 * 2] * is[12 * 2], ta = is[5 * 2] * is[6 * 2];
    const float ax = th * (ij[11 * 3] - ij[12 * 3]) + ta * (ij[5 * 3] - ij[6 * 3]);
    const float ay = th * (ij[11 * 3 + 1] - ij[12 * 3 + 1]) + ta * (ij[5 * 3 + 1] - ij[6 * 3 + 1]);
    const float len = sqrtf(ax * ax + ay * ay);
    const int good = len > YAW_MIN_ACROSS;
    cs[0] = good ? ay / len : 1.0f;
    cs[1] = good ? ax / len : 0.0f;
}

/* network.triangulation_geometry of one joint, times `factor` (its triangulated flag times the
 * geometry scale), into out[0..7): with w = confidence x present and d = ray_features[0:3] of
 * each view, turned into the person's frame by cs = (cos, sin) (x' = c x - s y, y' = s x + c y),
 * A = sum w (I - d d^T) / sum w; C = (A + ridge I)^-1 by the adjugate formula, as
 * C00, C11, C22, C01, C02, C12, each sign(c) log1p(|c|); then the w-weighted mean of
 * |ray_features[9:12]|. In double (the export's float32 differs from it by float32 rounding).
 * rf, cf, mk point at view 0 of the joint; views are J tokens apart. */
INLINE void geometry(int64_t V, int64_t J, int64_t F, const float *rf, const float *cf, const uint8_t *mk,
                     const float *cs, double ridge, float factor, float *out) {
    double wsum = 0.0, xx = 0.0, yy = 0.0, zz = 0.0, xy = 0.0, xz = 0.0, yz = 0.0, off = 0.0;
    for (int64_t v = 0; v < V; v++) {
        const float *r = rf + v * J * F;
        const double wv = (double)(cf[v * J] * (mk[v * J] ? 1.0f : 0.0f));
        const double dx = cs[0] * r[0] - cs[1] * r[1], dy = cs[1] * r[0] + cs[0] * r[1], dz = r[2];
        wsum += wv;
        xx += wv * dx * dx, yy += wv * dy * dy, zz += wv * dz * dz;
        xy += wv * dx * dy, xz += wv * dx * dz, yz += wv * dy * dz;
        off += wv * sqrt((double)r[9] * r[9] + (double)r[10] * r[10] + (double)r[11] * r[11]);
    }
    const double norm = wsum > (double)1e-6f ? wsum : (double)1e-6f; /* (the export's float32 clamp) */
    const double a = (wsum - xx) / norm + ridge, d = (wsum - yy) / norm + ridge, f = (wsum - zz) / norm + ridge;
    const double b = -xy / norm, c = -xz / norm, e = -yz / norm;
    const double c00 = d * f - e * e, c11 = a * f - c * c, c22 = a * d - b * b;
    const double c01 = c * e - b * f, c02 = b * e - c * d, c12 = b * c - a * e;
    const double det = a * c00 + b * c01 + c * c02;
    const double inv[6] = {c00, c11, c22, c01, c02, c12};
    for (int k = 0; k < 6; k++) out[k] = (float)signed_log1p(inv[k] / det) * factor;
    out[6] = (float)(off / norm) * factor;
}

/* Forward of B persons seen by V views. Returns 0, or -1 (bad sizes) / -3 (out of memory). */
INLINE int forward(panel_half_fn panel, const rumpl_net *w, int64_t B, int64_t V, const float *ray_features,
                   const float *confidence, const uint8_t *mask, const float *init_joints, const float *init_state,
                   float *out) {
    const int64_t D = w->dim, H = w->heads, J = w->joints, F = w->feats, Hd = w->hidden, P = w->prior_width;
    if (D <= 0 || H <= 0 || D % H || J <= 0 || F <= 0 || Hd <= 0 || B < 0 || V < 0 || P < 0) return -1;
    if (P > 0 && w->prior_geometry && F < 12) return -1; /* (the geometry reads ray features 0-2 and 9-11) */
    if (P > 0 && w->prior_yaw && J < 13) return -1;      /* (the frame reads the hips and shoulders) */
    if (B == 0) return 0;
    /* Layer by layer over all B persons (M = B J token rows), so each weight matrix is read
     * once per call; only the attention runs person by person. */
    const int64_t dh = D / H, T = V * J, M = B * J;
    const int64_t JP = J <= 32 ? 32 : J <= 64 ? 64 : J; /* score rows padded to a panel width */
    const int64_t FP = (w->prior_geometry ? 13 : 6) * J;  /* refiner inputs per person */
    const float eps = (float)w->eps;
    int64_t wide = 3 * D > Hd ? 3 * D : Hd;
    size_t need = (size_t)(T * (F + 1) + 2 * T * D + T * H + J * (1 + V) * H + J * H * D + 3 * M * D + M * wide +
                           J * JP + 2 * dh * JP + 5 * M + B * (FP + 2 * P + 3 * J + 2) + 64);
    float *buf = (float *)malloc(need * sizeof(float));
    if (!buf) return -3;
    float *tok_in = buf;                     /* (T, F + 1) one person's view tokens' inputs */
    float *views = tok_in + T * (F + 1);     /* (T, D) their embeddings */
    float *lnv = views + T * D;              /* (T, D) their LayerNorms */
    float *scores = lnv + T * D;             /* (T, H) */
    float *att = scores + T * H;             /* (J, H, 1 + V) */
    float *weighted = att + J * (1 + V) * H; /* (J, H, D) */
    float *x = weighted + J * H * D;         /* (M, D) joint tokens of all persons */
    float *ln = x + M * D;                   /* (M, D) */
    float *tmp = ln + M * D;                 /* (M, D) */
    float *hid = tmp + M * D;                /* (M, wide) */
    float *sc = hid + M * wide;              /* (J, JP) */
    float *kt = sc + J * JP;                 /* (dh, JP) one head's keys, transposed, zero-padded */
    float *vh = kt + dh * JP;                /* (J, dh) one head's values */
    float *start = vh + JP * dh;             /* (M, 5) */
    memset(kt, 0, (size_t)(dh * JP) * sizeof(float));
    float *feat = start + 5 * M;             /* (B, FP) refiner inputs */
    float *h1 = feat + B * FP;               /* (B, P) */
    float *h2 = h1 + B * P;                  /* (B, P) */
    float *corr = h2 + B * P;                /* (B, 3 J) */
    float *frame = corr + B * 3 * J;         /* (B, 2) the refiner's frame of each person */

    /* View Fusion (one block, fusion-token output only), person by person: x rows = attention output */
    for (int64_t b = 0; b < B; b++) {
        const float *rf = ray_features + b * T * F, *cf = confidence + b * T;
        const uint8_t *mk = mask + b * T;
        for (int64_t t = 0; t < T; t++) {
            memcpy(tok_in + t * (F + 1), rf + t * F, (size_t)F * sizeof(float));
            tok_in[t * (F + 1) + F] = cf[t];
        }
        gemm(T, F + 1, D, tok_in, F + 1, w->embed_t, w->embed_b, views, D, 0);
        layer_norm(T, D, views, w->f_n1_w, w->f_n1_b, eps, lnv);
        for (int64_t t = 0; t < T; t++) {
            for (int64_t h = 0; h < H; h++) {
                float sv = 0.0f;
                if (mk[t]) { /* f_score_w is passed transposed, (H, D) */
                    const float *r = lnv + t * D, *sw = w->f_score_w + h * D;
                    for (int64_t d = 0; d < D; d++) sv += r[d] * sw[d];
                    sv += w->f_score_b[h];
                }
                scores[t * H + h] = sv;
            }
        }
        for (int64_t j = 0; j < J; j++) {
            for (int64_t h = 0; h < H; h++) { /* softmax over [fusion token, present views] */
                float *a = att + (j * H + h) * (1 + V);
                float m = w->f_self_score[h];
                for (int64_t v = 0; v < V; v++)
                    if (mk[v * J + j] && scores[(v * J + j) * H + h] > m) m = scores[(v * J + j) * H + h];
                a[0] = exp_f(w->f_self_score[h] - m);
                float sum = a[0];
                for (int64_t v = 0; v < V; v++) {
                    a[1 + v] = mk[v * J + j] ? exp_f(scores[(v * J + j) * H + h] - m) : 0.0f;
                    sum += a[1 + v];
                }
                float inv = 1.0f / sum;
                for (int64_t v = 0; v <= V; v++) a[v] *= inv;
                float *wsum = weighted + (j * H + h) * D; /* weighted sum of the present views' LayerNorms */
                for (int64_t d = 0; d < D; d++) wsum[d] = 0.0f;
                for (int64_t v = 0; v < V; v++) {
                    if (!mk[v * J + j]) continue;
                    const float *r = lnv + (v * J + j) * D;
                    float av = a[1 + v];
                    for (int64_t d = 0; d < D; d++) wsum[d] += av * r[d];
                }
            }
        }
        /* per head: values = weighted . value_t[h] (D, dh), + a_0 * self_value[h] */
        float *tb = tmp + b * J * D;
        for (int64_t h = 0; h < H; h++)
            gemm(J, D, dh, weighted + h * D, H * D, w->f_value_t + h * D * dh, NULL, tb + h * dh, D, 0);
        for (int64_t j = 0; j < J; j++)
            for (int64_t h = 0; h < H; h++) {
                float a0 = att[(j * H + h) * (1 + V)];
                for (int64_t e = 0; e < dh; e++) tb[j * D + h * dh + e] += a0 * w->f_self_value[h * dh + e];
            }
    }
    gemm(M, D, D, tmp, D, w->f_proj_t, w->f_row_b, x, D, 0);
    mlp_residual(M, D, Hd, x, w->f_n2_w, w->f_n2_b, w->f_fc1_t, w->f_fc1_b, w->f_fc2_t, w->f_fc2_b, eps, ln, hid);
    layer_norm(M, D, x, w->vft_norm_w, w->vft_norm_b, eps, x);
    /* start embedding + joint embedding */
    for (int64_t r = 0; r < M; r++) {
        for (int k = 0; k < 3; k++) start[r * 5 + k] = init_joints[r * 3 + k];
        start[r * 5 + 3] = init_state[r * 2];
        start[r * 5 + 4] = init_state[r * 2 + 1];
    }
    gemm(M, 5, D, start, 5, w->init_t, NULL, x, D, 1);
    for (int64_t r = 0; r < M; r++)
        for (int64_t d = 0; d < D; d++) x[r * D + d] += w->joint_b[(r % J) * D + d];
    /* Pose Fusion Transformer: attention within each person */
    for (int64_t l = 0; l < w->pft_depth; l++) {
        const float *const *p = w->pft + l * B_COUNT;
        layer_norm(M, D, x, p[B_N1W], p[B_N1B], eps, ln);
        gemm(M, D, 3 * D, ln, D, p[B_QKV_T], p[B_QKV_B], hid, 3 * D, 0); /* q (scaled), k, v */
        for (int64_t b = 0; b < B; b++) {
            const float *qkv = hid + b * J * 3 * D;
            for (int64_t h = 0; h < H; h++) { /* scores = q k^T, softmax, . v */
                for (int64_t k = 0; k < J; k++)
                    for (int64_t e = 0; e < dh; e++) {
                        kt[e * JP + k] = qkv[k * 3 * D + D + h * dh + e];
                        vh[k * dh + e] = qkv[k * 3 * D + 2 * D + h * dh + e];
                    }
                gemm(J, dh, JP, qkv + h * dh, 3 * D, kt, NULL, sc, JP, 0); /* (columns >= J: unused) */
                for (int64_t i = 0; i < J; i++) softmax(J, sc + i * JP);
                gemm(J, J, dh, sc, JP, vh, NULL, tmp + b * J * D + h * dh, D, 0);
            }
        }
        gemm(M, D, D, tmp, D, p[B_PROJ_T], p[B_PROJ_B], x, D, 1);
        mlp_residual(M, D, Hd, x, p[B_N2W], p[B_N2B], p[B_FC1_T], p[B_FC1_B], p[B_FC2_T], p[B_FC2_B], eps, ln, hid);
    }
    layer_norm(M, D, x, w->pft_norm_w, w->pft_norm_b, eps, x);
    layer_norm(M, D, x, w->head_norm_w, w->head_norm_b, eps, x);
    /* per-joint heads and the correction scale */
    const float scale_step = (float)(w->scale_tri - w->scale_other), scale_other = (float)w->scale_other;
    for (int64_t r = 0; r < M; r++) {
        const int64_t j = r % J;
        const float tri = init_state[r * 2];
        for (int k = 0; k < 3; k++) {
            float dl = w->head_b[j * 3 + k];
            for (int64_t d = 0; d < D; d++) dl += x[r * D + d] * w->head_w[(j * D + d) * 3 + k];
            if (w->split_head) {
                float dt = w->head_tri_b[j * 3 + k];
                for (int64_t d = 0; d < D; d++) dt += x[r * D + d] * w->head_tri_w[(j * D + d) * 3 + k];
                dl = dl + tri * (dt - dl);
            }
            out[r * 3 + k] = init_joints[r * 3 + k] + dl * (tri * scale_step + scale_other);
        }
    }
    /* pose-prior refiner on the triangulated start, all persons at once */
    if (P > 0) {
        for (int64_t b = 0; b < B; b++) {
            const float *cf = confidence + b * T, *ij = init_joints + b * J * 3, *is = init_state + b * J * 2;
            const float *rf = ray_features + b * T * F;
            const uint8_t *mk = mask + b * T;
            float *fb = feat + b * FP, *cs = frame + b * 2;
            cs[0] = 1.0f, cs[1] = 0.0f;
            if (w->prior_yaw) yaw_frame(ij, is, cs);
            for (int64_t j = 0; j < J; j++) {
                float tri = is[j * 2], csum = 0.0f, cnt = 0.0f;
                const float px = ij[j * 3], py = ij[j * 3 + 1];
                fb[j * 3] = (cs[0] * px - cs[1] * py) * tri;
                fb[j * 3 + 1] = (cs[1] * px + cs[0] * py) * tri;
                fb[j * 3 + 2] = ij[j * 3 + 2] * tri;
                fb[3 * J + j] = tri;
                for (int64_t v = 0; v < V; v++) {
                    float present = mk[v * J + j] ? 1.0f : 0.0f;
                    csum += cf[v * J + j] * present;
                    cnt += present;
                }
                fb[4 * J + j] = csum;
                fb[5 * J + j] = cnt;
                if (w->prior_geometry) geometry(V, J, F, rf + j * F, cf + j, mk + j, cs, w->geometry_ridge,
                                                tri * (float)w->geometry_scale, fb + 6 * J + 7 * j);
            }
        }
        gemm(B, FP, P, feat, FP, w->prior_w1, w->prior_b1, h1, P, 0);
        gelu(B * P, h1);
        if (w->prior_half) /* (its P x P weights are most of the bytes a call reads) */
            gemm_half(panel, B, P, P, h1, P, (const half_t *)w->prior_w2, w->prior_b2, h2, P);
        else
            gemm(B, P, P, h1, P, (const float *)w->prior_w2, w->prior_b2, h2, P, 0);
        gelu(B * P, h2);
        gemm(B, P, 3 * J, h2, P, w->prior_w3, w->prior_b3, corr, 3 * J, 0);
        const float cap = (float)w->prior_cap, scale_tri = (float)w->scale_tri;
        for (int64_t r = 0; r < M; r++) {
            const float f = init_state[r * 2] * scale_tri, *cs = frame + (r / J) * 2;
            const float u = corr[r * 3] * f, v = corr[r * 3 + 1] * f; /* back from the person's frame */
            float c0 = cs[0] * u + cs[1] * v, c1 = cs[0] * v - cs[1] * u, c2 = corr[r * 3 + 2] * f;
            if (cap > 0.0f) {
                float len = sqrtf(c0 * c0 + c1 * c1 + c2 * c2);
                float g = cap / (len > 1e-12f ? len : 1e-12f);
                g = g < 1.0f ? g : 1.0f;
                c0 *= g, c1 *= g, c2 *= g;
            }
            out[r * 3] += c0, out[r * 3 + 1] += c1, out[r * 3 + 2] += c2;
        }
    }
    free(buf);
    return 0;
}

#define FORWARD_ARGS                                                                                           \
    const rumpl_net *w, int64_t B, int64_t V, const float *ray_features, const float *confidence,             \
        const uint8_t *mask, const float *init_joints, const float *init_state, float *out
#define FORWARD_CALL(panel) forward(panel, w, B, V, ray_features, confidence, mask, init_joints, init_state, out)

static int forward_base(FORWARD_ARGS) { return FORWARD_CALL(panel_half_base); }
#ifdef X86_DISPATCH
__attribute__((target("avx512f,avx512vl,avx512bw,avx512dq,fma,f16c"))) static int forward_avx512(FORWARD_ARGS) {
    return FORWARD_CALL(panel_half_avx512);
}
__attribute__((target("avx2,fma,f16c"))) static int forward_avx2(FORWARD_ARGS) {
    return FORWARD_CALL(panel_half_avx2);
}
#endif

typedef int (*forward_fn)(FORWARD_ARGS);

static forward_fn pick_forward(void) {
#ifdef X86_DISPATCH
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
        __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("fma") &&
        __builtin_cpu_supports("f16c"))
        return forward_avx512;
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("f16c"))
        return forward_avx2;
#endif
    return forward_base;
}

static forward_fn chosen = NULL; /* (set once; a benign race: every thread picks the same function) */

/* The forward of instruction-set level `isa` (2 AVX-512, 1 AVX2 + FMA + F16C, 0 baseline), or of the
 * best level this CPU has where isa < 0 or the CPU lacks it; returns the level now used. For
 * tests and benchmarks: every level computes the same function. */
int64_t rumpl_lift_net_use_isa(int64_t isa) {
    forward_fn best = pick_forward();
    chosen = best;
#ifdef X86_DISPATCH
    const int64_t top = best == forward_avx512 ? 2 : best == forward_avx2 ? 1 : 0;
    if (isa >= 0 && isa < top) chosen = isa == 1 ? forward_avx2 : forward_base;
    return chosen == forward_avx512 ? 2 : chosen == forward_avx2 ? 1 : 0;
#else
    (void)isa;
    return 0;
#endif
}

/* Forward of B persons seen by V views (see forward). Returns 0, or -1 (bad sizes) / -3 (out of memory). */
int rumpl_lift_net_forward(FORWARD_ARGS) {
    if (!chosen) chosen = pick_forward();
    return chosen(w, B, V, ray_features, confidence, mask, init_joints, init_state, out);
}

/* Makes the file a loadable extension module for setuptools; the functions above are
 * reached through ctypes, not through Python. */
static struct PyModuleDef lift_net_module = {PyModuleDef_HEAD_INIT, "_lift_net", NULL, -1, NULL};
PyMODINIT_FUNC PyInit__lift_net(void) { return PyModule_Create(&lift_net_module); }
