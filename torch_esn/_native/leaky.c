/*
 * Fused CPU kernels for the leaky echo-state recurrence over a whole sequence,
 *
 *     h[b, t] = retention[e] * h[b, t-1] + leak_rate[e] * tanh(pre[b, t] + W_e h[b, t-1]),
 *
 * where pre[b, t] = bias_e + V_e x[b, t] is computed on the fly from the K inputs x (the
 * input and any fed-back output) so that no (B, T, N) drive is ever stored,
 * with e = instance[b] and W_e either dense (E, N, N) row-major or CSR. Batch elements are
 * independent, so the caller splits [b_begin, b_end) across threads. Plain C, no Python
 * or torch headers: it compiles in well under a second. `omp simd` (with -fopenmp-simd,
 * no OpenMP runtime) lets the compiler vectorise the dot-product reductions.
 *
 * The block kernels, which run several batch elements of one instance together, are in
 * block.c.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "tanh.h"

/* One tanh per batch of n values, for the tests to compare against libm. */
void tanh_f64_many(int64_t n, const double *x, double *out) {
    _Pragma("omp simd")
    for (int64_t i = 0; i < n; ++i) out[i] = tanh_f64(x[i]);
}

/* OUT[i] = (W PREV)_i for the CSR rows RP[0..N] of one instance, four rows at a time, each
 * summed in its own order (n = RP[i] … RP[i + 1] − 1, as every kernel here sums a row): the
 * four chains of dependent additions overlap, and the sums are bit for bit the plain loop's. */
#define CSR_ROWS(REAL, RP, PREV, OUT)                                                       \
    {                                                                                       \
        const int64_t *rows_ = (RP);                                                        \
        const REAL *in_ = (PREV);                                                           \
        REAL *out_ = (OUT);                                                                 \
        int64_t i_ = 0;                                                                     \
        for (; i_ + 4 <= N; i_ += 4) {                                                      \
            const int64_t n0 = rows_[i_], n1 = rows_[i_ + 1], n2 = rows_[i_ + 2];           \
            const int64_t n3 = rows_[i_ + 3], n4 = rows_[i_ + 4];                           \
            int64_t common = n1 - n0;                                                       \
            common = common < n2 - n1 ? common : n2 - n1;                                   \
            common = common < n3 - n2 ? common : n3 - n2;                                   \
            common = common < n4 - n3 ? common : n4 - n3;                                   \
            REAL s0 = 0, s1 = 0, s2 = 0, s3 = 0;                                            \
            for (int64_t q = 0; q < common; ++q) {                                          \
                s0 += val[n0 + q] * in_[col[n0 + q]];                                       \
                s1 += val[n1 + q] * in_[col[n1 + q]];                                       \
                s2 += val[n2 + q] * in_[col[n2 + q]];                                       \
                s3 += val[n3 + q] * in_[col[n3 + q]];                                       \
            }                                                                               \
            for (int64_t q = n0 + common; q < n1; ++q) s0 += val[q] * in_[col[q]];         \
            for (int64_t q = n1 + common; q < n2; ++q) s1 += val[q] * in_[col[q]];         \
            for (int64_t q = n2 + common; q < n3; ++q) s2 += val[q] * in_[col[q]];         \
            for (int64_t q = n3 + common; q < n4; ++q) s3 += val[q] * in_[col[q]];         \
            out_[i_] = s0, out_[i_ + 1] = s1, out_[i_ + 2] = s2, out_[i_ + 3] = s3;         \
        }                                                                                   \
        for (; i_ < N; ++i_) {                                                              \
            REAL s = 0;                                                                     \
            for (int64_t q = rows_[i_]; q < rows_[i_ + 1]; ++q) s += val[q] * in_[col[q]];  \
            out_[i_] = s;                                                                   \
        }                                                                                   \
    }

/* OUT[i] = (W PREV)_i for one instance's rows in sliced ELLPACK form, sorted by length:
 * position p of the order is row ROWS[p] (N: padding) with LEN[p] entries; slice c holds
 * WIDTH[c] slots per row, slot q of its r-th row at values/columns BASE[c] + q·SLICE + r (the
 * slots past a row's own are padding, never added). A slice's SLICE rows are summed side by
 * side in vector lanes, each in its CSR order, so the sums are bit for bit CSR_ROWS's; the
 * gathers of PREV replace four scalar chains. */
#define SLICE 8
#define SLICED_ROWS(REAL, LEN, BASE, WIDTH, ROWS, PREV, OUT)                               \
    {                                                                                       \
        const int32_t *len_ = (LEN), *width_ = (WIDTH), *rows_ = (ROWS);                    \
        const int64_t *base_ = (BASE);                                                      \
        const REAL *in_ = (PREV);                                                           \
        REAL *out_ = (OUT);                                                                 \
        for (int64_t c_ = 0; c_ * SLICE < N; ++c_) {                                        \
            REAL s_[SLICE];                                                                 \
            for (int r_ = 0; r_ < SLICE; ++r_) s_[r_] = 0;                                  \
            const int32_t *l_ = len_ + c_ * SLICE, *k_ = sliced_col + base_[c_];            \
            const REAL *v_ = sliced_val + base_[c_];                                        \
            for (int32_t q_ = 0; q_ < width_[c_]; ++q_) {                                   \
                _Pragma("omp simd")                                                         \
                for (int r_ = 0; r_ < SLICE; ++r_) {                                        \
                    const REAL t_ = s_[r_] + v_[q_ * SLICE + r_] * in_[k_[q_ * SLICE + r_]]; \
                    s_[r_] = q_ < l_[r_] ? t_ : s_[r_];                                     \
                }                                                                           \
            }                                                                               \
            for (int r_ = 0; r_ < SLICE; ++r_) {                                            \
                const int32_t row_ = rows_[c_ * SLICE + r_];                                \
                if (row_ < N) out_[row_] = s_[r_];                                          \
            }                                                                               \
        }                                                                                   \
    }

#define DEFINE_KERNELS(SUFFIX, REAL, TANH)                                                  \
    void leaky_dense_##SUFFIX(int64_t b_begin, int64_t b_end, int64_t T, int64_t N,         \
                              int64_t K, const REAL *x, const int64_t *instance,            \
                              const REAL *w_in, const REAL *bias, const REAL *weight,       \
                              const REAL *retention, const REAL *leak_rate, const REAL *h0, \
                              REAL *out) {                                                  \
        for (int64_t b = b_begin; b < b_end; ++b) {                                         \
            const int64_t e = instance[b];                                                  \
            const REAL *w = weight + e * N * N;                                             \
            const REAL r = retention[e], g = leak_rate[e];                                  \
            const REAL *prev = h0 + b * N;                                                  \
            for (int64_t t = 0; t < T; ++t) {                                               \
                const REAL *u = x + (b * T + t) * K;                                        \
                REAL *cur = out + (b * T + t) * N;                                          \
                for (int64_t i = 0; i < N; ++i) {                                           \
                    const REAL *row = w + i * N;                                            \
                    REAL s = 0;                                                             \
                    _Pragma("omp simd reduction(+ : s)")                                    \
                    for (int64_t j = 0; j < N; ++j) s += row[j] * prev[j];                  \
                    const REAL *v = w_in + (e * N + i) * K;                                 \
                    REAL d = bias[e * N + i];                                               \
                    for (int64_t m = 0; m < K; ++m) d += v[m] * u[m];                       \
                    cur[i] = s + d;                                                         \
                }                                                                           \
                _Pragma("omp simd")                                                         \
                for (int64_t i = 0; i < N; ++i) cur[i] = r * prev[i] + g * TANH(cur[i]);    \
                prev = cur;                                                                 \
            }                                                                               \
        }                                                                                   \
    }                                                                                       \
                                                                                            \
    void leaky_csr_##SUFFIX(int64_t b_begin, int64_t b_end, int64_t T, int64_t N,           \
                            int64_t K, const REAL *x, const int64_t *instance,              \
                            const REAL *w_in, const REAL *bias, const int64_t *row_ptr,     \
                            const int32_t *col, const REAL *val, const REAL *retention,     \
                            const REAL *leak_rate, const REAL *h0, REAL *out) {             \
        for (int64_t b = b_begin; b < b_end; ++b) {                                         \
            const int64_t e = instance[b];                                                  \
            const int64_t *rp = row_ptr + e * (N + 1);                                      \
            const REAL r = retention[e], g = leak_rate[e];                                  \
            const REAL *prev = h0 + b * N;                                                  \
            for (int64_t t = 0; t < T; ++t) {                                               \
                const REAL *u = x + (b * T + t) * K;                                        \
                REAL *cur = out + (b * T + t) * N;                                          \
                CSR_ROWS(REAL, rp, prev, cur) /* the block kernel's sums, bit for bit */    \
                for (int64_t i = 0; i < N; ++i) {                                           \
                    const REAL *v = w_in + (e * N + i) * K;                                 \
                    REAL d = bias[e * N + i];                                               \
                    for (int64_t m = 0; m < K; ++m) d += v[m] * u[m];                       \
                    cur[i] = cur[i] + d;                                                    \
                }                                                                           \
                _Pragma("omp simd")                                                         \
                for (int64_t i = 0; i < N; ++i) cur[i] = r * prev[i] + g * TANH(cur[i]);    \
                prev = cur;                                                                 \
            }                                                                               \
        }                                                                                   \
    }

DEFINE_KERNELS(f32, float, tanh_f32)
DEFINE_KERNELS(f64, double, tanh_f64)

/* One leaky-integrator update of already summed activations: for each instance e, each of
 * its k states j and each of the C activations c computed from that state,
 * out[e, j, c, :] = r_e h[e, j, :] + g_e tanh(act[e, j, c, :]); h == NULL means r = 0, g = 1
 * (out = tanh(act)). The per-step paths (single steps, candidate actions) use it so their
 * tanh is the sequence kernels' own. */
#define DEFINE_ADVANCE(SUFFIX, REAL, TANH)                                                  \
    void leaky_advance_##SUFFIX(int64_t E, int64_t k, int64_t C, int64_t N, const REAL *h,  \
                                const REAL *act, const REAL *retention,                     \
                                const REAL *leak_rate, REAL *out) {                         \
        for (int64_t e = 0; e < E; ++e) {                                                   \
            const REAL r = h ? retention[e] : 0, g = h ? leak_rate[e] : 1;                  \
            for (int64_t j = 0; j < k; ++j) {                                               \
                const REAL *x = h ? h + (e * k + j) * N : 0;                                \
                for (int64_t c = 0; c < C; ++c) {                                           \
                    const int64_t row = ((e * k + j) * C + c) * N;                          \
                    const REAL *a = act + row;                                              \
                    REAL *o = out + row;                                                    \
                    if (x) {                                                                \
                        _Pragma("omp simd")                                                 \
                        for (int64_t i = 0; i < N; ++i) o[i] = r * x[i] + g * TANH(a[i]);   \
                    } else {                                                                \
                        _Pragma("omp simd")                                                 \
                        for (int64_t i = 0; i < N; ++i) o[i] = TANH(a[i]);                  \
                    }                                                                       \
                }                                                                           \
            }                                                                               \
        }                                                                                   \
    }

DEFINE_ADVANCE(f32, float, tanh_f32)
DEFINE_ADVANCE(f64, double, tanh_f64)

/* C candidate updates from each of k states per instance, the recurrent term computed once
 * per state: out[e, j, c, i] = r_e h[e, j, i] + g_e tanh(s + d) with s = (W_e h[e, j])_i and
 * d = bias[e, i] + sum_m w_in[e, i, m] u[e, j, c, m], every sum in the order the sequence
 * kernels use (C = 1 is one step of the per-element sequence kernel, bit for bit). The input
 * weights come transposed, w_in_t[e, m, i], and d is summed for all N units at once into
 * `drive` (N values of scratch): each unit's sum is still taken in the order m = 0 … M − 1.
 * Row (e, j, c) of `out` starts at ((e k + j) C + c) · stride (stride ≥ N: the rows may sit
 * inside a wider feature matrix); `squares`, if not NULL, gets out² at the same places. */
#define CANDIDATES_BODY(REAL, TANH, RECURRENT)                                              \
    for (int64_t e = 0; e < E; ++e) {                                                       \
        const REAL r = retention[e], g = leak_rate[e];                                      \
        const REAL *vt = w_in_t + e * M * N;                                                \
        const REAL *be = bias + e * N;                                                      \
        for (int64_t j = 0; j < k; ++j) {                                                   \
            const REAL *prev = h + (e * k + j) * N;                                         \
            const REAL *uj = u + (e * k + j) * C * M;                                       \
            REAL *o = out + (e * k + j) * C * stride;                                       \
            RECURRENT /* (W h)_i into o[i] */                                               \
            for (int64_t c = C - 1; c >= 0; --c) { /* row 0 last: it holds s */              \
                const REAL *uc = uj + c * M;                                                \
                REAL *oc = o + c * stride;                                                  \
                memcpy(drive, be, N * sizeof(REAL));                                        \
                for (int64_t m = 0; m < M; ++m) {                                           \
                    const REAL *vm = vt + m * N, um = uc[m];                                \
                    _Pragma("omp simd")                                                     \
                    for (int64_t i = 0; i < N; ++i) drive[i] += vm[i] * um;                 \
                }                                                                           \
                _Pragma("omp simd")                                                         \
                for (int64_t i = 0; i < N; ++i)                                             \
                    oc[i] = r * prev[i] + g * TANH(o[i] + drive[i]);                        \
                if (squares) {                                                              \
                    REAL *qc = squares + ((e * k + j) * C + c) * stride;                    \
                    _Pragma("omp simd")                                                     \
                    for (int64_t i = 0; i < N; ++i) qc[i] = oc[i] * oc[i];                  \
                }                                                                           \
            }                                                                               \
        }                                                                                   \
    }


#define RECURRENT_DENSE(REAL)                                                               \
    for (int64_t i = 0; i < N; ++i) {                                                       \
        const REAL *row = weight + (e * N + i) * N;                                         \
        REAL s = 0;                                                                         \
        _Pragma("omp simd reduction(+ : s)")                                                \
        for (int64_t c = 0; c < N; ++c) s += row[c] * prev[c];                              \
        o[i] = s;                                                                           \
    }

#define DEFINE_CANDIDATES(SUFFIX, REAL, TANH)                                               \
    void leaky_candidates_csr_##SUFFIX(int64_t E, int64_t k, int64_t C, int64_t N,          \
                                       int64_t M, const REAL *h, const REAL *u,             \
                                       const REAL *w_in_t, const REAL *bias,                \
                                       const int32_t *len, const int64_t *base,             \
                                       const int32_t *width, const int32_t *rows,           \
                                       const int32_t *sliced_col,                           \
                                       const REAL *sliced_val, const REAL *retention,       \
                                       const REAL *leak_rate, REAL *out, REAL *drive,       \
                                       int64_t stride, REAL *squares) {                     \
        const int64_t slices = (N + SLICE - 1) / SLICE;                                     \
        CANDIDATES_BODY(REAL, TANH,                                                         \
                        SLICED_ROWS(REAL, len + e * slices * SLICE, base + e * slices,      \
                                    width + e * slices, rows + e * slices * SLICE, prev, o)) \
    }                                                                                       \
                                                                                            \
    void leaky_candidates_dense_##SUFFIX(int64_t E, int64_t k, int64_t C, int64_t N,        \
                                         int64_t M, const REAL *h, const REAL *u,           \
                                         const REAL *w_in_t, const REAL *bias,              \
                                         const REAL *weight, const REAL *retention,         \
                                         const REAL *leak_rate, REAL *out, REAL *drive,     \
                                         int64_t stride, REAL *squares) {                   \
        CANDIDATES_BODY(REAL, TANH, RECURRENT_DENSE(REAL))                                  \
    }

DEFINE_CANDIDATES(f32, float, tanh_f32)
DEFINE_CANDIDATES(f64, double, tanh_f64)

/* Cholesky factors of E symmetric n x n matrices in place, by LAPACK's potrf as torch's own
 * library exports it (`potrf`: the routine torch.linalg.cholesky calls, passed in by
 * address): each matrix a[e], row-major, is handed over as the column-major matrix aᵀ with
 * uplo = 'L', so it reads a[e]'s upper triangle and leaves Uᵀ there, U the upper factor with
 * Uᵀ U = a[e]; info[e] is potrf's (0, or the order of the first minor not positive
 * definite). The loop over the batch is torch's own, here rather than in Python. */
typedef void potrf_f64_fn(const char *, const int *, double *, const int *, int *);
typedef void potrf_f32_fn(const char *, const int *, float *, const int *, int *);

#define DEFINE_CHOLESKY(SUFFIX, REAL)                                                       \
    void cholesky_upper_##SUFFIX(int64_t E, int64_t n, REAL *a, int32_t *info,              \
                                 void *potrf) {                                             \
        const char uplo = 'L';                                                              \
        const int size = (int)n;                                                            \
        for (int64_t e = 0; e < E; ++e) {                                                   \
            int status = 0;                                                                 \
            ((potrf_##SUFFIX##_fn *)potrf)(&uplo, &size, a + e * n * n, &size, &status);    \
            info[e] = status;                                                               \
        }                                                                                   \
    }

DEFINE_CHOLESKY(f64, double)
DEFINE_CHOLESKY(f32, float)
