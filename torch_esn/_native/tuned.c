/*
 * The tuned reservoir's recurrence (torch_esn.tune.recurrence) and its backward pass over
 * a whole sequence, for CSR bases W0 of E instances:
 *
 *     a[t] = d[t] + radius * W0 x[t-1],   y[t] = tanh a[t],   x[t] = r x[t-1] + leak y[t],
 *
 * and, from the end, with g[t] = grad[t] + (what flows back from x[t+1]),
 *
 *     delta[t] = leak (1 - y[t]^2) g[t],   back[t] = W0^T delta[t],
 *     flows back to x[t-1]: r g[t] + radius back[t]   (nothing where t % truncation == 0),
 *
 * summing x[t-1]·back[t], x[t-1]·g[t] and y[t]·g[t] (in double) into the gradients of the
 * radius, the retention and the leak. W0^T comes as its own CSR (the transpose's rows), so both passes
 * gather. Arrays are instance-major (E, T, N); instances are independent, so the caller
 * splits [e_begin, e_end) across threads.
 */
#include <stdint.h>
#include <string.h>

#include "tanh.h"

#define DEFINE_TUNED(SUFFIX, REAL, TANH)                                                    \
    void tuned_forward_csr_##SUFFIX(int64_t e_begin, int64_t e_end, int64_t T, int64_t N,   \
                                    const REAL *drive, const int64_t *row_ptr,              \
                                    const int32_t *col, const REAL *val, const REAL *radius,\
                                    const REAL *retention, const REAL *leak, const REAL *h0,\
                                    REAL *states, REAL *squashed) {                         \
        for (int64_t e = e_begin; e < e_end; ++e) {                                         \
            const int64_t *rp = row_ptr + e * (N + 1);                                      \
            const REAL a = radius[e], r = retention[e], g = leak[e];                        \
            const REAL *prev = h0 + e * N;                                                  \
            for (int64_t t = 0; t < T; ++t) {                                               \
                const int64_t at = (e * T + t) * N;                                         \
                const REAL *d = drive + at;                                                 \
                REAL *x = states + at, *y = squashed + at;                                  \
                for (int64_t i = 0; i < N; ++i) {                                           \
                    REAL s = 0;                                                             \
                    for (int64_t q = rp[i]; q < rp[i + 1]; ++q) s += val[q] * prev[col[q]]; \
                    y[i] = d[i] + a * s;                                                    \
                }                                                                           \
                _Pragma("omp simd")                                                         \
                for (int64_t i = 0; i < N; ++i) y[i] = TANH(y[i]);                          \
                for (int64_t i = 0; i < N; ++i) x[i] = r * prev[i] + g * y[i];              \
                prev = x;                                                                   \
            }                                                                               \
        }                                                                                   \
    }                                                                                       \
                                                                                            \
    void tuned_backward_csr_##SUFFIX(int64_t e_begin, int64_t e_end, int64_t T, int64_t N,  \
                                     int64_t truncation, const int64_t *row_ptr_t,          \
                                     const int32_t *col_t, const REAL *val_t,               \
                                     const REAL *radius, const REAL *retention,             \
                                     const REAL *leak, const REAL *h0, const REAL *states,  \
                                     const REAL *squashed, const REAL *grad, REAL *delta,   \
                                     REAL *sums, REAL *carry, REAL *scratch) {              \
        for (int64_t e = e_begin; e < e_end; ++e) {                                         \
            const int64_t *rp = row_ptr_t + e * (N + 1);                                    \
            const REAL a = radius[e], r = retention[e], lk = leak[e];                       \
            REAL *c = carry + e * N, *g = scratch + e * N;                                  \
            double s_radius = 0, s_retention = 0, s_leak = 0;                               \
            memset(c, 0, (size_t)N * sizeof(REAL));                                         \
            for (int64_t t = T - 1; t >= 0; --t) {                                          \
                const int64_t at = (e * T + t) * N;                                         \
                const REAL *y = squashed + at, *dl = grad + at;                             \
                const REAL *prev = t ? states + at - N : h0 + e * N;                        \
                REAL *d = delta + at;                                                       \
                for (int64_t i = 0; i < N; ++i) {                                           \
                    g[i] = dl[i] + c[i];                                                    \
                    d[i] = lk * (1 - y[i] * y[i]) * g[i];                                   \
                    s_retention += prev[i] * g[i];                                          \
                    s_leak += y[i] * g[i];                                                  \
                }                                                                           \
                const int cut = truncation > 0 && t % truncation == 0;                      \
                for (int64_t j = 0; j < N; ++j) {                                           \
                    REAL b = 0;                                                             \
                    for (int64_t q = rp[j]; q < rp[j + 1]; ++q) b += val_t[q] * d[col_t[q]];\
                    s_radius += prev[j] * b;                                                \
                    c[j] = cut ? 0 : r * g[j] + a * b;                                      \
                }                                                                           \
            }                                                                               \
            sums[3 * e] = (REAL)s_radius, sums[3 * e + 1] = (REAL)s_retention;            \
            sums[3 * e + 2] = (REAL)s_leak;                                                 \
        }                                                                                   \
    }

DEFINE_TUNED(f64, double, tanh_f64)
DEFINE_TUNED(f32, float, tanh_f32)
