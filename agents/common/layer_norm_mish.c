/* LayerNorm, its affine map and Mish in one pass over each row, forward and backward: what every
 * hidden layer of TD-MPC2 does after its matrix product. Built and loaded by fused.py. In torch
 * these are ~8 elementwise passes and as many allocations; here a row stays in L1 throughout.
 *
 * x: (rows, dim), row-major; gain and bias: one (dim) vector per member, member = row / rows_per_member
 * (a single network: rows_per_member = rows). Mish(h) = h tanh(softplus(h)) = h n / (n + 2) with
 * n = e (e + 2), e = exp(min(h, 20)), as in nets.Mish. */
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <omp.h>

#define EPS 1e-5f
#define PARALLEL_MIN 32768  /* elements: below this one thread is faster than waking another */

/* exp(x) for x <= 20 to ~2 ulp, branch-free so loops of it vectorise: 2^k exp(r), |r| <= ln2 / 2. */
static inline float exp_capped(float x) {
    x = x < -87.0f ? -87.0f : x;  /* exp underflows to 0 below; a ternary, not fmaxf, so it vectorises */
    float k = fmaf(x, 1.44269504f, 12582912.0f) - 12582912.0f;  /* round to nearest: adding 1.5 * 2^23 drops the fraction */
    float r = fmaf(k, -0.693145752f, x);
    r = fmaf(k, -1.42860677e-6f, r);
    /* Cephes' expf polynomial, evaluated in Estrin's order: a shorter dependency chain than Horner's */
    float r2 = r * r;
    float p01 = fmaf(1.66666657e-1f, r, 5.0e-1f), p23 = fmaf(8.33345205e-3f, r, 4.16657962e-2f);
    float p45 = fmaf(1.98756912e-4f, r, 1.39819994e-3f);
    float p = fmaf(fmaf(p45, r2, p23), r2, p01);
    p = fmaf(p, r2, r) + 1.0f;
    int32_t bits = ((int32_t)k + 127) << 23;
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

#define LANES 32  /* independent partial sums: one running sum would wait on each add's latency */

static inline void row_moments(const float *x, int dim, float *mean, float *rstd) {
    float sum[LANES] = {0}, sq[LANES] = {0};
    int j = 0;
    for (; j + LANES <= dim; j += LANES)
        for (int l = 0; l < LANES; l++) sum[l] += x[j + l];
    float m = 0.0f;
    for (; j < dim; j++) m += x[j];
    for (int l = 0; l < LANES; l++) m += sum[l];
    m /= dim;
    for (j = 0; j + LANES <= dim; j += LANES)
        for (int l = 0; l < LANES; l++) sq[l] += (x[j + l] - m) * (x[j + l] - m);
    float v = 0.0f;
    for (; j < dim; j++) v += (x[j] - m) * (x[j] - m);
    for (int l = 0; l < LANES; l++) v += sq[l];
    *mean = m;
    *rstd = 1.0f / sqrtf(v / dim + EPS);
}

/* y = Mish(LayerNorm(x) gain + bias); mean and rstd (rows) are written for the backward pass. */
void forward(const float *x, const float *gain, const float *bias, float *y, float *mean, float *rstd,
             int64_t rows, int dim, int64_t rows_per_member) {
#pragma omp parallel for schedule(static) if (rows * dim >= PARALLEL_MIN)
    for (int64_t i = 0; i < rows; i++) {
        const float *xi = x + i * dim, *g = gain + (i / rows_per_member) * dim, *b = bias + (i / rows_per_member) * dim;
        float *yi = y + i * dim, m, s;
        row_moments(xi, dim, &m, &s);
        mean[i] = m, rstd[i] = s;
#pragma omp simd
        for (int j = 0; j < dim; j++) {
            float h = fmaf((xi[j] - m) * s, g[j], b[j]);
            float e = exp_capped(h < 20.0f ? h : 20.0f), e2 = e + 2.0f;
            yi[j] = (h * e * e2) / fmaf(e, e2, 2.0f);  /* h n / (n + 2): numerator and denominator side by side */
        }
    }
}

/* From dy: dx, and each of at most `threads` threads' sums of d gain and d bias (threads x members x
 * dim, zeroed and summed over threads by the caller), recomputing h from x, mean and rstd. */
void backward(const float *x, const float *gain, const float *bias, const float *mean, const float *rstd,
              const float *dy, float *dx, float *dgain, float *dbias, int64_t rows, int dim,
              int64_t rows_per_member, int64_t members, int threads) {
#pragma omp parallel num_threads(threads) if (rows * dim >= PARALLEL_MIN)
    {
        float *dg_thread = dgain + (int64_t)omp_get_thread_num() * members * dim;
        float *db_thread = dbias + (int64_t)omp_get_thread_num() * members * dim;
#pragma omp for schedule(static)
        for (int64_t i = 0; i < rows; i++) {
            int64_t k = i / rows_per_member;
            const float *xi = x + i * dim, *g = gain + k * dim, *b = bias + k * dim, *dyi = dy + i * dim;
            float *dxi = dx + i * dim, *dg = dg_thread + k * dim, *db = db_thread + k * dim;
            float m = mean[i], s = rstd[i], sum_d = 0.0f, sum_dx = 0.0f;
#pragma omp simd reduction(+ : sum_d, sum_dx)
            for (int j = 0; j < dim; j++) {
                float xhat = (xi[j] - m) * s, h = fmaf(xhat, g[j], b[j]);
                float e = exp_capped(h < 20.0f ? h : 20.0f), n = e * (e + 2.0f), t = n / (n + 2.0f);
                float dh = dyi[j] * fmaf(h * (1.0f - t * t), e / (e + 1.0f), t);
                dg[j] += dh * xhat;
                db[j] += dh;
                float dxhat = dh * g[j];
                dxi[j] = dxhat;
                sum_d += dxhat;
                sum_dx += dxhat * xhat;
            }
            float mean_d = sum_d / dim, mean_dx = sum_dx / dim;
#pragma omp simd
            for (int j = 0; j < dim; j++) dxi[j] = s * (dxi[j] - mean_d - (xi[j] - m) * s * mean_dx);
        }
    }
}
