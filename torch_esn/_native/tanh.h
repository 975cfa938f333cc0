/*
 * The kernels' tanh: vectorisable rational (float32) and expm1-based (float64) forms,
 * included by leaky.c and tuned.c.
 */
#ifndef TORCH_ESN_TANH_H
#define TORCH_ESN_TANH_H

#include <stdint.h>
#include <string.h>

/* tanh for float32 as a rational function, |error| < 1e-6 (Eigen's ptanh_float
 * coefficients); vectorisable, unlike libm's tanhf. */
static inline float tanh_f32(float x) {
    const float clamp = 7.90531110763549805f;
    x = x > clamp ? clamp : (x < -clamp ? -clamp : x);
    const float x2 = x * x;
    float p = -2.76076847742355e-16f;
    p = p * x2 + 2.00018790482477e-13f;
    p = p * x2 - 8.60467152213735e-11f;
    p = p * x2 + 5.12229709037114e-08f;
    p = p * x2 + 1.48572235717979e-05f;
    p = p * x2 + 6.37261928875436e-04f;
    p = p * x2 + 4.89352455891786e-03f;
    float q = 1.19825839466702e-06f;
    q = q * x2 + 1.18534705686654e-04f;
    q = q * x2 + 2.26843463243900e-03f;
    q = q * x2 + 4.89352518554385e-03f;
    return x * p / q;
}

/* tanh for float64 as expm1(2x) / (expm1(2x) + 2), within 3 ulp of libm's tanh (checked
 * against it on a dense grid in the tests) and vectorisable: libm's tanh costs ~15 ns per
 * call here, more than the rest of a sparse reservoir step. expm1(y) = 2^n (e^r − 1) +
 * (2^n − 1) with y = n ln 2 + r, |r| ≤ ln 2 / 2 (Cody-Waite split of ln 2), e^r − 1 by its
 * Taylor series to r^13 (truncation < 1e-17 relative). |x| > 19 rounds to ±1 anyway. */
static inline double tanh_f64(double input) {
    const double clamp = 19.0;
    /* NaN: computed on 0 (no undefined integer conversion), returned as NaN at the end */
    double x = input == input ? input : 0.0;
    x = x > clamp ? clamp : (x < -clamp ? -clamp : x);
    const double y = 2.0 * x;
    const double shift = 0x1.8p52; /* adding and subtracting it rounds to an integer */
    const double shifted = y * 1.4426950408889634 + shift;
    const double n = shifted - shift;
    const double r = (y - n * 6.93147180369123816490e-01) - n * 1.90821492927058770002e-10;
    double p = 1.0 / 6227020800.0;
    p = p * r + 1.0 / 479001600.0;
    p = p * r + 1.0 / 39916800.0;
    p = p * r + 1.0 / 3628800.0;
    p = p * r + 1.0 / 362880.0;
    p = p * r + 1.0 / 40320.0;
    p = p * r + 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r * r + r; /* e^r − 1 */
    /* n sits in the low bits of `shifted`: reading it there, not by a double-to-integer
     * conversion, keeps the loop vectorisable without AVX-512 (|n| ≤ 55: a normal 2^n) */
    uint64_t shifted_bits;
    memcpy(&shifted_bits, &shifted, sizeof shifted_bits);
    const uint64_t bits = (shifted_bits - UINT64_C(0x4338000000000000) + 1023) << 52;
    double scale; /* 2^n */
    memcpy(&scale, &bits, sizeof scale);
    const double em1 = scale * p + (scale - 1.0);
    return input == input ? em1 / (em1 + 2.0) : input;
}

#endif
