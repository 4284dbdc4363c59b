/* CPU kernels built and loaded by fused.py.
 *
 * forward and backward: a linear layer's bias, the dropout mask, LayerNorm, its affine map and Mish
 * in a few passes over each row, what every hidden layer of TD-MPC2 does after its matrix product. In
 * torch these are ~9 elementwise passes and as many allocations; here a row stays in L1 throughout,
 * and the matrix product is a plain one (no pass to copy its bias into its output).
 * x: (rows, dim), row-major, the product without its bias; lbias (the linear layer's bias), gain and
 * bias: one (dim) vector per member, member = row / rows_per_member (one network: rows_per_member =
 * rows). v = (x + lbias) keep; h = LayerNorm(v) gain + bias; Mish(h) = h tanh(softplus(h)) =
 * h n / (n + 2) with n = e (e + 2), e = exp(min(h, 20)), as in nets.Mish.
 *
 * layer_norm_simnorm: the same for a latent's output layer, LayerNorm then SimNorm (a softmax over
 * each group of units); backward takes its gradient too (`group` > 0).
 *
 * two_hot_decode: a reward or Q prediction from its two-hot logits (math.TwoHot.decode). */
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

/* tanh(softplus(h)) = n / (n + 2), n = e (e + 2), from e = exp(min(h, 20)). */
static inline float tanh_softplus(float e) {
    float n = e * (e + 2.0f);
    return n / (n + 2.0f);
}

/* A row of the layer's input, v = (x + l) keep (keep: the dropout multiplier, or NULL for none), into
 * v: the loops after it read one array, so they vectorise. */
static inline void load_row(const float *x, const float *l, const float *keep, float *v, int dim) {
    if (keep) {
#pragma omp simd
        for (int j = 0; j < dim; j++) v[j] = (x[j] + l[j]) * keep[j];
    } else {
#pragma omp simd
        for (int j = 0; j < dim; j++) v[j] = x[j] + l[j];
    }
}

/* 16 floats, one AVX-512 register (two AVX2 ones): explicit vectors, so that their lanes are added as
 * a tree. An `omp simd` reduction adds its 16 lanes one after another, a chain of ~64 cycles a sum. */
typedef float lanes __attribute__((vector_size(64)));

static inline lanes load_lanes(const float *p) {
    lanes a;
    memcpy(&a, p, sizeof a);
    return a;
}

/* Halves added to halves, a tree of 4 adds, not a chain of 15. The halves are vector types too:
 * through an array of 16 floats gcc went by the stack, 1.02-1.06x the kernels' time. */
typedef float half_lanes __attribute__((vector_size(32)));
typedef float quarter_lanes __attribute__((vector_size(16)));

static inline float lanes_sum(lanes a) {
    half_lanes low, high;
    memcpy(&low, &a, sizeof low);
    memcpy(&high, (const char *)&a + sizeof low, sizeof high);
    low += high;
    quarter_lanes l, h;
    memcpy(&l, &low, sizeof l);
    memcpy(&h, (const char *)&low + sizeof l, sizeof h);
    l += h;
    return (l[0] + l[2]) + (l[1] + l[3]);
}

/* A row's sum of (v - shift) or of its square: four vectors a step, so that no add waits on the last. */
static inline float row_sum(const float *v, int dim, float shift, int square) {
    lanes s[4] = {{0}};
    int j = 0;
    for (; j + 64 <= dim; j += 64)
        for (int k = 0; k < 4; k++) {
            lanes d = load_lanes(v + j + 16 * k) - shift;
            s[k] += square ? d * d : d;
        }
    for (; j + 16 <= dim; j += 16) {
        lanes d = load_lanes(v + j) - shift;
        s[0] += square ? d * d : d;
    }
    float total = lanes_sum((s[0] + s[1]) + (s[2] + s[3]));
    for (; j < dim; j++) total += square ? (v[j] - shift) * (v[j] - shift) : v[j] - shift;
    return total;
}

static inline void row_moments(const float *v, int dim, float *mean, float *rstd) {
    float m = row_sum(v, dim, 0.0f, 0) / dim;
    *mean = m;
    *rstd = 1.0f / sqrtf(row_sum(v, dim, m, 1) / dim + EPS);
}

/* y = Mish(LayerNorm((x + lbias) keep) gain + bias), keep (rows x dim) the dropout multiplier or NULL;
 * y may be x. For the backward pass, mean and rstd (rows) are written unless NULL. */
void forward(const float *x, const float *lbias, const float *keep, const float *gain, const float *bias,
             float *y, float *mean, float *rstd, int64_t rows, int dim, int64_t rows_per_member) {
#pragma omp parallel for schedule(static) if (rows * dim >= PARALLEL_MIN)
    for (int64_t i = 0; i < rows; i++) {
        int64_t k = (i / rows_per_member) * dim;
        const float *g = gain + k, *b = bias + k;
        float v[dim], *yi = y + i * dim, m, s;
        load_row(x + i * dim, lbias + k, keep ? keep + i * dim : NULL, v, dim);
        row_moments(v, dim, &m, &s);
        if (mean) mean[i] = m, rstd[i] = s;
        /* Three passes over the row in L1, not one: one loop from v to Mish is a ~70-cycle chain of
         * dependent operations per vector, longer than the core overlaps (1.2-1.6x slower, same values) */
#pragma omp simd
        for (int j = 0; j < dim; j++) {
            float h = fmaf((v[j] - m) * s, g[j], b[j]);
            yi[j] = h;
            v[j] = h < 20.0f ? h : 20.0f;
        }
#pragma omp simd
        for (int j = 0; j < dim; j++) v[j] = exp_capped(v[j]);  /* v: e from here */
#pragma omp simd
        for (int j = 0; j < dim; j++) yi[j] *= tanh_softplus(v[j]);
    }
}

/* dMish/dh = t + h (1 - t^2) sigmoid(h), t = n / d, d = n + 2, sigmoid(h) = e / (e + 1); with n + 1 =
 * (e + 1)^2 that is (n d + 4 h e (e + 1)) / d^2, one division. The backward recomputes it from h rather
 * than reading one the forward saved: as fast where measured, and one activation less held per layer. */
static inline float mish_slope(float h) {
    float e = exp_capped(h < 20.0f ? h : 20.0f), n = e * (e + 2.0f), d = n + 2.0f;
    return fmaf(n, d, 4.0f * h * e * (e + 1.0f)) / (d * d);
}

/* A row's first backward pass: dh = dy slope, slope = dMish/dh (`mish`) or SimNorm's output y, dxhat
 * = dh gain into dx, the sums of dxhat and of dxhat xhat that LayerNorm's gradient needs and, with
 * `params`, the row's share of d gain and d bias. `mish` and `params` are constants where it is
 * called, so each call is its own vector loop. */
static inline __attribute__((always_inline)) void row_gradients(const float *v, const float *dy, const float *y,
                                                                const float *g, const float *b, float m, float s,
                                                                float *dx, float *dg, float *db, int dim, int mish,
                                                                int params, float *sum_d, float *sum_dx) {
    float total_d = 0.0f, total_dx = 0.0f;
#pragma omp simd reduction(+ : total_d, total_dx)
    for (int j = 0; j < dim; j++) {
        float xhat = (v[j] - m) * s, dh = dy[j] * (mish ? mish_slope(fmaf(xhat, g[j], b[j])) : y[j]);
        if (params) {
            dg[j] += dh * xhat;
            db[j] += dh;
        }
        float dxhat = dh * g[j];
        dx[j] = dxhat;
        total_d += dxhat;
        total_dx += dxhat * xhat;
    }
    *sum_d = total_d, *sum_dx = total_dx;
}

/* From dy: dx (= d lbias per row, keep applied) and, unless they are NULL (the parameters take no
 * gradient), d lbias, d gain and d bias (members x dim each). Each of at most `threads` threads sums
 * its rows' share into its own slice of partials (threads x 3 x members x dim, uninitialised), then
 * the slices are added in thread order: the same sums every run, and no zero-filled buffers or
 * reductions for the caller to launch.
 * group = 0: Mish's, dh = dy dMish/dh (y unused). group > 0: SimNorm's, y its output, dh = y (dy - sum
 * over y's group of dy y) (bias unused: may be NULL). */
void backward(const float *x, const float *lbias, const float *keep, const float *gain, const float *bias,
              const float *mean, const float *rstd, const float *y, const float *dy, float *dx, float *dlbias,
              float *dgain, float *dbias, float *partials,
              int64_t rows, int dim, int64_t rows_per_member, int64_t members, int threads, int group) {
    const int64_t per_param = members * dim, width = 3 * per_param;  /* a slice: d lbias, d gain, d bias */
    float *out[3] = {dlbias, dgain, dbias};
#pragma omp parallel num_threads(threads) if (rows * dim >= PARALLEL_MIN)
    {
        int used = omp_get_num_threads();
        float *mine = dgain ? partials + (int64_t)omp_get_thread_num() * width : NULL;
        if (mine) memset(mine, 0, width * sizeof(float));
#pragma omp for schedule(static)
        for (int64_t i = 0; i < rows; i++) {
            int64_t k = (i / rows_per_member) * dim;
            const float *g = gain + k, *b = bias ? bias + k : NULL, *dyi = dy + i * dim;
            const float *ki = keep ? keep + i * dim : NULL;
            const float *yi = group ? y + i * dim : NULL;
            float *dxi = dx + i * dim;
            float *dl = mine ? mine + k : NULL, *dg = mine ? mine + per_param + k : NULL;
            float *db = mine ? mine + 2 * per_param + k : NULL;
            float v[dim], m = mean[i], s = rstd[i], sum_d, sum_dx, centred[group ? dim : 1];
            load_row(x + i * dim, lbias + k, ki, v, dim);
            if (group) {  /* dh = y (dy - c), c the group's sum of dy y: the loop below takes dy - c */
                for (int start = 0; start < dim; start += group) {
                    float c = 0.0f;
                    for (int j = start; j < start + group; j++) c += dyi[j] * yi[j];
                    for (int j = start; j < start + group; j++) centred[j] = dyi[j] - c;
                }
                dyi = centred;
            }
            /* each inlined with its constants: a loop without the unused work (a call kept the tests, 2x slower) */
            if (group && mine)
                row_gradients(v, dyi, yi, g, b, m, s, dxi, dg, db, dim, 0, 1, &sum_d, &sum_dx);
            else if (group)
                row_gradients(v, dyi, yi, g, b, m, s, dxi, dg, db, dim, 0, 0, &sum_d, &sum_dx);
            else if (mine)
                row_gradients(v, dyi, yi, g, b, m, s, dxi, dg, db, dim, 1, 1, &sum_d, &sum_dx);
            else
                row_gradients(v, dyi, yi, g, b, m, s, dxi, dg, db, dim, 1, 0, &sum_d, &sum_dx);
            float mean_d = sum_d / dim, mean_dx = sum_dx / dim;
#pragma omp simd
            for (int j = 0; j < dim; j++) dxi[j] = s * (dxi[j] - mean_d - (v[j] - m) * s * mean_dx);
            if (ki) {
#pragma omp simd
                for (int j = 0; j < dim; j++) dxi[j] *= ki[j];
            }
            if (mine) {
#pragma omp simd
                for (int j = 0; j < dim; j++) dl[j] += dxi[j];
            }
        }  /* the loop's implied barrier: every slice is complete below */
        if (mine) {
#pragma omp for schedule(static)
            for (int64_t j = 0; j < width; j++) {
                float total = 0.0f;
                for (int t = 0; t < used; t++) total += partials[t * width + j];
                out[j / per_param][j % per_param] = total;
            }
        }
    }
}

/* A softmax over each run of `group` values of v (dim of them, a multiple of group; overwritten) into
 * y. Each group is shifted by its max; one vector loop of exp over the row does the costly part. The
 * loops over groups are vectorised across groups, each group's max and sum in its scalar order (the
 * same values): one group at a time, a chain of dependent operations, made the kernel 1.2-1.5x slower. */
static inline void softmax_groups(float *v, float *y, int dim, int group) {
    int groups = dim / group;
#pragma omp simd
    for (int q = 0; q < groups; q++) {
        float *u = v + q * group, top = u[0];
        for (int p = 1; p < group; p++) top = u[p] > top ? u[p] : top;
        for (int p = 0; p < group; p++) u[p] -= top;
    }
#pragma omp simd
    for (int j = 0; j < dim; j++) v[j] = exp_capped(v[j]);
#pragma omp simd
    for (int q = 0; q < groups; q++) {
        const float *u = v + q * group;
        float *w = y + q * group, total = 0.0f;
        for (int p = 0; p < group; p++) total += u[p];
        float scale = 1.0f / total;
        for (int p = 0; p < group; p++) w[p] = u[p] * scale;
    }
}

/* y = SimNorm(LayerNorm(x + lbias) gain + bias), a softmax over each run of `group` units; y may be x
 * unless a gradient is taken (backward reads x). One network (no ensemble). mean and rstd (rows) are
 * written for backward unless NULL. */
void layer_norm_simnorm(const float *x, const float *lbias, const float *gain, const float *bias, float *y,
                        float *mean, float *rstd, int64_t rows, int dim, int group) {
#pragma omp parallel for schedule(static) if (rows * dim >= PARALLEL_MIN)
    for (int64_t i = 0; i < rows; i++) {
        float v[dim], m, s;
        load_row(x + i * dim, lbias, NULL, v, dim);
        row_moments(v, dim, &m, &s);
        if (mean) mean[i] = m, rstd[i] = s;
#pragma omp simd
        for (int j = 0; j < dim; j++) v[j] = fmaf((v[j] - m) * s, gain[j], bias[j]);
        if (group == 8)  /* TD-MPC2's: a constant group, whose loops the compiler unrolls */
            softmax_groups(v, y + i * dim, dim, 8);
        else
            softmax_groups(v, y + i * dim, dim, group);
    }
}

/* Two-hot decoding (math.TwoHot.decode) without a gradient: out = symexp(sum_j softmax(logits)_j bin_j)
 * per row of `bins` logits, with bin_j = vmin + j step. */
void two_hot_decode(const float *logits, float *out, int64_t rows, int bins, float vmin, float step) {
#pragma omp parallel for schedule(static) if (rows * bins >= PARALLEL_MIN)
    for (int64_t i = 0; i < rows; i++) {
        const float *row = logits + i * bins;
        float top = row[0], total = 0.0f, weighted = 0.0f;
#pragma omp simd reduction(max : top)
        for (int j = 0; j < bins; j++) top = row[j] > top ? row[j] : top;
#pragma omp simd reduction(+ : total, weighted)
        for (int j = 0; j < bins; j++) {
            float e = exp_capped(row[j] - top);
            total += e;
            weighted += e * (float)j;
        }
        float x = fmaf(step, weighted / total, vmin);
        out[i] = copysignf(expm1f(fabsf(x)), x);
    }
}
