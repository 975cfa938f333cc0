/*
 * The block kernels: k batch elements of one instance run together through
 *
 *     h[b, t] = r_e h[b, t-1] + g_e tanh(bias_e + V_e x[b, t] + W_e h[b, t-1]),
 *
 * their states held in `scratch` unit-major in panels of COLUMNS elements: panel p holds
 * elements p·COLUMNS … as an (N, width) block of its own (width COLUMNS, the last one's the
 * rest of kp: k rounded up to whole vectors, the padding computed on zeros and never read
 * back), so that a unit's values for a panel are one contiguous run and a panel's states
 * stream through the cache without set conflicts. Each unit's recurrent sums for a panel
 * stay in vector registers while that unit's weights stream past, so W is read once per
 * step and panel, and each weight is one broadcast multiply-add on the panel's values.
 * For CSR weights the sums are the per-element kernel's, in the same order, bit for bit
 * (`leaky_csr_*` in leaky.c), so a sequence's states do not depend on how many run beside
 * it; for dense weights the per-element kernel's dot products are vectorised reductions,
 * equal to rounding only.
 *
 * Element b (in the rows of x, h0 and the outputs: rows[b], or b where rows is NULL, so
 * that a caller need not gather its batch into order) runs for lengths[b] ≤ T steps;
 * within a block the lengths must not increase, so the elements still running at step t
 * are a prefix and the others cost nothing (and their inputs past their ends are never
 * read). h0 NULL starts every element from zeros. Outputs, each optional (NULL: not
 * written): every state (`out`, (B, T, N), steps t < lengths[b]), the last state (`last`,
 * (B, N), at step lengths[b] − 1) and the sum of the states (`sum`, (B, N), over
 * t < lengths[b]).
 */
#include <stdint.h>
#include <string.h>

#include "tanh.h"

/* Elements whose recurrent sums one pass over a unit's weights keeps in registers: 32, in
 * 512-bit vectors where the CPU has them (two of float32, four of float64; on a Zen 5 core
 * the recurrent products ran 20 % faster than in 256-bit ones), else in 256-bit ones. The
 * caller's scratch holds leaky_block_scratch_*(N, K, k) values. */
#define COLUMNS 32
#if defined(__AVX512F__)
#define VECTOR_BYTES 64
#else
#define VECTOR_BYTES 32
#endif
#define ROW(b) (rows ? rows[b] : (b))
typedef float vec_f32 __attribute__((vector_size(VECTOR_BYTES)));
typedef double vec_f64 __attribute__((vector_size(VECTOR_BYTES)));

/* The new pre-activations of unit i for NV vectors of elements at offset j of the panel at
 * P (states) / C (new values), `pw` wide: C[i, j] = (W h)_i + (bias_i + sum_m V_im x_m),
 * each sum in the per-element kernel's order. WEIGHTS(body) runs body for row i's weights
 * w_ at columns c_, in order. */
#define BLOCK_UNIT(NV, WEIGHTS)                                                             \
    {                                                                                       \
        vec s_[NV], d_[NV];                                                                 \
        for (int q_ = 0; q_ < NV; ++q_) s_[q_] = (vec){0};                                  \
        WEIGHTS({                                                                           \
            const scalar *p_ = P + c_ * pw + j;                                             \
            for (int q_ = 0; q_ < NV; ++q_) {                                               \
                vec v_;                                                                     \
                memcpy(&v_, p_ + q_ * lanes, sizeof(vec));                                  \
                s_[q_] += w_ * v_;                                                          \
            }                                                                               \
        })                                                                                  \
        const scalar *vi_ = w_in + (e * N + i) * K;                                         \
        for (int q_ = 0; q_ < NV; ++q_) d_[q_] = (vec){0} + bias[e * N + i];                \
        for (int64_t m_ = 0; m_ < K; ++m_) {                                                \
            const scalar *xm_ = xin + m_ * kp + j0 + j;                                     \
            for (int q_ = 0; q_ < NV; ++q_) {                                               \
                vec v_;                                                                     \
                memcpy(&v_, xm_ + q_ * lanes, sizeof(vec));                                 \
                d_[q_] += vi_[m_] * v_;                                                     \
            }                                                                               \
        }                                                                                   \
        for (int q_ = 0; q_ < NV; ++q_) {                                                   \
            const vec a_ = s_[q_] + d_[q_];                                                 \
            memcpy(C + i * pw + j + q_ * lanes, &a_, sizeof(vec));                          \
        }                                                                                   \
    }

#define CSR_MATRIX(REAL) const int64_t *row_ptr, const int32_t *col, const REAL *val
#define CSR_WEIGHTS(BODY)                                                                   \
    for (int64_t n_ = row_ptr[e * (N + 1) + i]; n_ < row_ptr[e * (N + 1) + i + 1]; ++n_) {  \
        const scalar w_ = val[n_];                                                          \
        const int64_t c_ = col[n_];                                                         \
        BODY                                                                                \
    }

#define DENSE_MATRIX(REAL) const REAL *weight
#define DENSE_WEIGHTS(BODY)                                                                 \
    for (int64_t c_ = 0; c_ < N; ++c_) {                                                    \
        const scalar w_ = weight[(e * N + i) * N + c_];                                     \
        BODY                                                                                \
    }

/* The panel from element j0: its width pw and the aw of its elements below UPTO. */
#define PANEL(UPTO)                                                                         \
    const int64_t pw = kp - j0 < COLUMNS ? kp - j0 : COLUMNS;                               \
    const int64_t aw = (UPTO) - j0 < pw ? (UPTO) - j0 : pw;

#define DEFINE_BLOCK_KERNEL(NAME, SUFFIX, REAL, TANH, MATRIX, WEIGHTS)                      \
    void leaky_block_##NAME##_##SUFFIX(int64_t b_begin, int64_t b_end, int64_t e,           \
                                       int64_t T, int64_t N, int64_t K, const REAL *x,      \
                                       const REAL *w_in, const REAL *bias, MATRIX(REAL),    \
                                       const REAL *retention, const REAL *leak_rate,        \
                                       const REAL *h0, const int64_t *lengths,              \
                                       const int64_t *rows, REAL *out, REAL *last,          \
                                       REAL *sum, REAL *scratch) {                          \
        typedef REAL scalar;                                                                \
        typedef vec_##SUFFIX vec;                                                           \
        const int64_t lanes = sizeof(vec) / sizeof(REAL);                                   \
        const int64_t k = b_end - b_begin, kp = (k + lanes - 1) / lanes * lanes;            \
        const REAL r = retention[e], g = leak_rate[e];                                      \
        REAL *prev = scratch, *cur = prev + N * kp, *total = cur + N * kp;                  \
        REAL *xin = total + N * kp;                                                         \
        memset(scratch, 0, (3 * N + K) * kp * sizeof(REAL));                                \
        for (int64_t j0 = 0; h0 && j0 < k; j0 += COLUMNS) { /* NULL h0: from zeros */       \
            PANEL(k)                                                                        \
            for (int64_t j = 0; j < aw; ++j) {                                              \
                const REAL *h = h0 + ROW(b_begin + j0 + j) * N;                             \
                for (int64_t i = 0; i < N; ++i) prev[j0 * N + i * pw + j] = h[i];           \
            }                                                                               \
        }                                                                                   \
        int64_t active = k; /* elements still running: a prefix */                          \
        for (int64_t t = 0; t < T; ++t) {                                                   \
            while (active > 0 && lengths[b_begin + active - 1] <= t) --active;              \
            if (active == 0) break;                                                         \
            const int64_t width = (active + lanes - 1) / lanes * lanes;                     \
            for (int64_t m = 0; m < K; ++m) {                                               \
                REAL *xm = xin + m * kp;                                                    \
                for (int64_t j = 0; j < active; ++j)                                        \
                    xm[j] = x[(ROW(b_begin + j) * T + t) * K + m];                          \
                for (int64_t j = active; j < width; ++j) xm[j] = 0;                         \
            }                                                                               \
            for (int64_t j0 = 0; j0 < width; j0 += COLUMNS) {                               \
                PANEL(width)                                                                \
                const REAL *P = prev + j0 * N;                                              \
                REAL *C = cur + j0 * N;                                                     \
                for (int64_t i = 0; i < N; ++i) {                                           \
                    int64_t j = 0;                                                          \
                    if (aw == COLUMNS) {                                                    \
                        BLOCK_UNIT(COLUMNS / (VECTOR_BYTES / sizeof(REAL)), WEIGHTS)        \
                    } else {                                                                \
                        /* the rest in runs of 4, 2 and 1 vectors (one pass over the \
                         * weights each) */                                                 \
                        for (; j + 4 * lanes <= aw; j += 4 * lanes) BLOCK_UNIT(4, WEIGHTS)  \
                        for (; j + 2 * lanes <= aw; j += 2 * lanes) BLOCK_UNIT(2, WEIGHTS)  \
                        for (; j < aw; j += lanes) BLOCK_UNIT(1, WEIGHTS)                   \
                    }                                                                       \
                    REAL *a = C + i * pw;                                                   \
                    const REAL *p = P + i * pw;                                             \
                    _Pragma("omp simd")                                                     \
                    for (int64_t q = 0; q < aw; ++q) a[q] = r * p[q] + g * TANH(a[q]);      \
                }                                                                           \
            }                                                                               \
            for (int64_t j0 = 0; j0 < active; j0 += COLUMNS) {                              \
                PANEL(active)                                                               \
                const REAL *C = cur + j0 * N;                                               \
                REAL *S = total + j0 * N;                                                   \
                if (sum)                                                                    \
                    for (int64_t i = 0; i < N; ++i) {                                       \
                        _Pragma("omp simd")                                                 \
                        for (int64_t q = 0; q < aw; ++q) S[i * pw + q] += C[i * pw + q];    \
                    }                                                                       \
                if (out)                                                                    \
                    for (int64_t j = 0; j < aw; ++j) {                                      \
                        REAL *o = out + (ROW(b_begin + j0 + j) * T + t) * N;                \
                        for (int64_t i = 0; i < N; ++i) o[i] = C[i * pw + j];               \
                    }                                                                       \
                if (last) /* the elements whose last step this is end the prefix */         \
                    for (int64_t j = aw - 1;                                                \
                         j >= 0 && lengths[b_begin + j0 + j] == t + 1; --j) {               \
                        REAL *o = last + ROW(b_begin + j0 + j) * N;                         \
                        for (int64_t i = 0; i < N; ++i) o[i] = C[i * pw + j];               \
                    }                                                                       \
            }                                                                               \
            REAL *swap = prev;                                                              \
            prev = cur;                                                                     \
            cur = swap;                                                                     \
        }                                                                                   \
        for (int64_t j0 = 0; sum && j0 < k; j0 += COLUMNS) {                                \
            PANEL(k)                                                                        \
            for (int64_t j = 0; j < aw; ++j) {                                              \
                REAL *o = sum + ROW(b_begin + j0 + j) * N;                                  \
                for (int64_t i = 0; i < N; ++i) o[i] = total[j0 * N + i * pw + j];         \
            }                                                                               \
        }                                                                                   \
    }

#define DEFINE_BLOCK_KERNELS(SUFFIX, REAL, TANH)                                            \
    DEFINE_BLOCK_KERNEL(csr, SUFFIX, REAL, TANH, CSR_MATRIX, CSR_WEIGHTS)                   \
    DEFINE_BLOCK_KERNEL(dense, SUFFIX, REAL, TANH, DENSE_MATRIX, DENSE_WEIGHTS)             \
    /* The scratch values a block of k elements needs: two state buffers, the sums and the \
     * inputs of one step, k rounded up to whole vectors. */                                \
    int64_t leaky_block_scratch_##SUFFIX(int64_t N, int64_t K, int64_t k) {                 \
        const int64_t lanes = sizeof(vec_##SUFFIX) / sizeof(REAL);                          \
        return (3 * N + K) * ((k + lanes - 1) / lanes * lanes);                             \
    }

DEFINE_BLOCK_KERNELS(f32, float, tanh_f32)
DEFINE_BLOCK_KERNELS(f64, double, tanh_f64)
