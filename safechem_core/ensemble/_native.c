/* The estimator's compiled kernels (optional; safechem_core/ensemble/native.py loads them and
 * the torch code paths compute the same numbers where they were not built):
 *
 * gemm_int8  the int8-weight GEMM of the "int8" precision (safechem_core/ensemble/int8.py):
 *              out[m, n, r] = scale[m, r] * sum_k q[m, r, k] * z[m, n, k] + bias[m, r]
 *            q (M, R, K) int8, scale and bias (M, R) float32, z (M, N, K) float32, out (M, N, R)
 *            float32, all C-contiguous, K a multiple of 32. Every product q * z is exact in
 *            float32 and the sums accumulate in float32. At N = 1 (one env, a robot) a step is
 *            one pass over the weights, so int8 weights halve the bytes of bfloat16; the AVX-512
 *            loop converts each 16 weights to float32 once and uses them for up to 4 envs.
 *
 * lstm_cell  the element-wise LSTM update after a layer's GEMM, in one pass instead of seven
 *            torch ops: for each of `rows` rows, gate segments i, f, o, g of `span` values each
 *            (float32 or bfloat16, consecutive), the cell state c (float32, in place) and h
 *            written to one or two destinations (float32 or bfloat16, rounded to nearest even):
 *              c = sigmoid(f) c + sigmoid(i) tanh(g),   h = sigmoid(o) tanh(c)
 *            exp is evaluated to ~1e-7 relative error (Cephes' polynomial).
 *
 * gemv_bf16  one env's bfloat16 GEMM of the "bfloat16" precision, out[m, r] = bf16(sum_k
 *            w[m, r, k] z[m, k]), w (M, R, K), z (M, K), out (M, R) bfloat16, C-contiguous: exact
 *            products, float32 accumulation, rounded to nearest even once, as oneDNN's GEMM
 *            does at more envs. With AVX512_BF16 (vdpbf16ps, 32 products per instruction) it
 *            streams the weights faster than the library GEMM at one env; without it the
 *            caller uses the library GEMM.
 *
 * Work is shared out over OpenMP threads (`n_threads`, the caller's torch thread count) with
 * the GIL released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <string.h>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define SAFECHEM_X86 1
#define AVX512 __attribute__((target("avx512f,avx512bw,avx512vl")))
#endif

#define ROW_BLOCK 32 /* rows per work unit shared out to the threads */

static int use_avx512 = 0, have_avx512 = 0, have_bf16_dot = 0;

/* GNU libgomp's threads do not survive fork(): a forked child (a process pool with the "fork"
 * start method) that entered a parallel region after its parent had would hang. After a fork
 * the kernels run on the calling thread alone. */
static volatile int forked = 0;
static void note_fork(void) { forked = 1; }

typedef void (*unit_fn)(const void *ctx, int64_t u);

/* unit(ctx, u) for u in [0, units), shared out in contiguous parts over `n_threads` OpenMP
 * threads when `parallel` (each thread then streams one contiguous part of the weights). */
static void for_units(unit_fn unit, const void *ctx, int64_t units, int n_threads, int parallel) {
#ifdef _OPENMP
#pragma omp parallel for schedule(static) num_threads(n_threads) if (parallel && !forked)
#endif
    for (int64_t u = 0; u < units; ++u) unit(ctx, u);
    (void)n_threads;
    (void)parallel;
}

/* Work unit u of a per-member row loop: member *m, rows [*r0, *r1). */
static inline void row_block(int64_t u, int64_t rows, int64_t *m, int64_t *r0, int64_t *r1) {
    const int64_t blocks = (rows + ROW_BLOCK - 1) / ROW_BLOCK;
    *m = u / blocks;
    *r0 = (u % blocks) * ROW_BLOCK;
    *r1 = *r0 + ROW_BLOCK < rows ? *r0 + ROW_BLOCK : rows;
}

static inline int64_t row_units(int64_t m_count, int64_t rows) {
    return m_count * ((rows + ROW_BLOCK - 1) / ROW_BLOCK);
}


typedef struct {
    const int8_t *q;
    const float *scale, *bias, *z;
    float *out;
    int64_t m_count, rows, k, n;
} gemm_args;

/* Portable rows r0..r1 of member m: 16 partial sums per dot product so the compiler can
 * vectorise the inner loop without reassociating float additions itself. */
static void rows_generic(const gemm_args *a, int64_t m, int64_t r0, int64_t r1) {
    const int64_t K = a->k, N = a->n, R = a->rows;
    for (int64_t r = r0; r < r1; ++r) {
        const int8_t *row = a->q + (m * R + r) * K;
        for (int64_t n = 0; n < N; ++n) {
            const float *zn = a->z + (m * N + n) * K;
            float part[16] = {0};
            for (int64_t k = 0; k < K; k += 16)
                for (int j = 0; j < 16; ++j) part[j] += (float)row[k + j] * zn[k + j];
            float acc = 0.0f;
            for (int j = 0; j < 16; ++j) acc += part[j];
            a->out[(m * N + n) * R + r] = acc * a->scale[m * R + r] + a->bias[m * R + r];
        }
    }
}

#ifdef SAFECHEM_X86
AVX512 static inline __m512 load_q16(const int8_t *p) {
    return _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(_mm_loadu_si128((const __m128i *)p)));
}

AVX512 static void rows_avx512(const gemm_args *a,
                                                                     int64_t m, int64_t r0,
                                                                     int64_t r1) {
    const int64_t K = a->k, N = a->n, R = a->rows;
    const float *zm = a->z + m * N * K;
    const float *sc = a->scale + m * R, *bi = a->bias + m * R;
    float *om = a->out + m * N * R;
    int64_t r = r0;
    if (N == 1) { /* two rows at a time, two accumulators each: four independent FMA chains */
        for (; r + 2 <= r1; r += 2) {
            const int8_t *q0 = a->q + (m * R + r) * K, *q1 = q0 + K;
            __m512 a00 = _mm512_setzero_ps(), a01 = a00, a10 = a00, a11 = a00;
            for (int64_t k = 0; k < K; k += 32) {
                __m512 z0 = _mm512_loadu_ps(zm + k), z1 = _mm512_loadu_ps(zm + k + 16);
                a00 = _mm512_fmadd_ps(load_q16(q0 + k), z0, a00);
                a01 = _mm512_fmadd_ps(load_q16(q0 + k + 16), z1, a01);
                a10 = _mm512_fmadd_ps(load_q16(q1 + k), z0, a10);
                a11 = _mm512_fmadd_ps(load_q16(q1 + k + 16), z1, a11);
            }
            om[r] = _mm512_reduce_add_ps(_mm512_add_ps(a00, a01)) * sc[r] + bi[r];
            om[r + 1] = _mm512_reduce_add_ps(_mm512_add_ps(a10, a11)) * sc[r + 1] + bi[r + 1];
        }
    }
    for (; r < r1; ++r) { /* one row, envs four at a time: each weight converted once per 4 */
        const int8_t *row = a->q + (m * R + r) * K;
        for (int64_t n0 = 0; n0 < N; n0 += 4) {
            const int64_t nb = N - n0 < 4 ? N - n0 : 4;
            __m512 acc[4] = {_mm512_setzero_ps(), _mm512_setzero_ps(), _mm512_setzero_ps(),
                             _mm512_setzero_ps()};
            for (int64_t k = 0; k < K; k += 16) {
                const __m512 w = load_q16(row + k);
                for (int64_t j = 0; j < nb; ++j)
                    acc[j] = _mm512_fmadd_ps(w, _mm512_loadu_ps(zm + (n0 + j) * K + k), acc[j]);
            }
            for (int64_t j = 0; j < nb; ++j)
                om[(n0 + j) * R + r] = _mm512_reduce_add_ps(acc[j]) * sc[r] + bi[r];
        }
    }
}
#endif

static void gemm_unit(const void *ctx, int64_t u) {
    const gemm_args *a = (const gemm_args *)ctx;
    int64_t m, r0, r1;
    row_block(u, a->rows, &m, &r0, &r1);
#ifdef SAFECHEM_X86
    if (use_avx512) {
        rows_avx512(a, m, r0, r1);
        return;
    }
#endif
    rows_generic(a, m, r0, r1);
}

/* ---------------------------------------------------------------- lstm_cell */

typedef struct {
    const void *g;
    float *c;
    void *h0, *h1;
    int64_t rows, span, g_row, c_row, h0_row, h1_row;
    int g_bf16, h_bf16;
} cell_args;

static inline float bf16_to_f32(uint16_t v) {
    uint32_t u = (uint32_t)v << 16;
    float f;
    memcpy(&f, &u, 4);
    return f;
}

static inline uint16_t f32_to_bf16(float f) { /* round to nearest even; finite inputs */
    uint32_t u;
    memcpy(&u, &f, 4);
    u += 0x7FFFu + ((u >> 16) & 1u);
    return (uint16_t)(u >> 16);
}

static inline float sigmoidf_(float x) { return 1.0f / (1.0f + expf(-x)); }

static void cell_generic(const cell_args *a, int64_t row, int64_t t0, int64_t t1) {
    const int64_t L = a->span;
    for (int64_t t = t0; t < t1; ++t) {
        float gv[4];
        for (int k = 0; k < 4; ++k) {
            const int64_t at = row * a->g_row + k * L + t;
            gv[k] = a->g_bf16 ? bf16_to_f32(((const uint16_t *)a->g)[at]) : ((const float *)a->g)[at];
        }
        float *c = a->c + row * a->c_row + t;
        const float cn = sigmoidf_(gv[1]) * *c + sigmoidf_(gv[0]) * tanhf(gv[3]);
        const float h = sigmoidf_(gv[2]) * tanhf(cn);
        *c = cn;
        void *dst[2] = {a->h0, a->h1};
        const int64_t stride[2] = {a->h0_row, a->h1_row};
        for (int d = 0; d < 2; ++d) {
            if (!dst[d]) continue;
            const int64_t at = row * stride[d] + t;
            if (a->h_bf16)
                ((uint16_t *)dst[d])[at] = f32_to_bf16(h);
            else
                ((float *)dst[d])[at] = h;
        }
    }
}

#ifdef SAFECHEM_X86

AVX512 static inline __m512 exp16(__m512 x) { /* Cephes expf: range reduction + degree 5 */
    x = _mm512_min_ps(_mm512_max_ps(x, _mm512_set1_ps(-87.3f)), _mm512_set1_ps(88.3f));
    const __m512 n = _mm512_roundscale_ps(_mm512_mul_ps(x, _mm512_set1_ps(1.44269504088896341f)),
                                          _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    __m512 r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693359375f), x);
    r = _mm512_fnmadd_ps(n, _mm512_set1_ps(-2.12194440e-4f), r);
    __m512 p = _mm512_set1_ps(1.9875691500e-4f);
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.3981999507e-3f));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(8.3334519073e-3f));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(4.1665795894e-2f));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.6666665459e-1f));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(5.0000001201e-1f));
    p = _mm512_fmadd_ps(p, _mm512_mul_ps(r, r), _mm512_add_ps(r, _mm512_set1_ps(1.0f)));
    return _mm512_scalef_ps(p, n);
}

AVX512 static inline __m512 sigmoid16(__m512 x) {
    const __m512 one = _mm512_set1_ps(1.0f);
    return _mm512_div_ps(one, _mm512_add_ps(one, exp16(_mm512_sub_ps(_mm512_setzero_ps(), x))));
}

AVX512 static inline __m512 tanh16(__m512 x) { /* sign(x) (1 - e^-2|x|) / (1 + e^-2|x|) */
    const __m512 one = _mm512_set1_ps(1.0f);
    const __m512 ax = _mm512_abs_ps(x);
    const __m512 e = exp16(_mm512_mul_ps(ax, _mm512_set1_ps(-2.0f)));
    const __m512 t = _mm512_div_ps(_mm512_sub_ps(one, e), _mm512_add_ps(one, e));
    const __m512i sign = _mm512_and_si512(_mm512_castps_si512(x), _mm512_set1_epi32((int)0x80000000u));
    return _mm512_castsi512_ps(_mm512_or_si512(_mm512_castps_si512(t), sign));
}

AVX512 static inline __m512 load_g16(const cell_args *a, int64_t at, __mmask16 k) {
    if (a->g_bf16) {
        const __m256i v = _mm256_maskz_loadu_epi16(k, (const uint16_t *)a->g + at);
        return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(v), 16));
    }
    return _mm512_maskz_loadu_ps(k, (const float *)a->g + at);
}

AVX512 static inline void store_h16(const cell_args *a, void *dst, int64_t at, __m512 h,
                                    __mmask16 k) {
    if (!a->h_bf16) {
        _mm512_mask_storeu_ps((float *)dst + at, k, h);
        return;
    }
    __m512i u = _mm512_castps_si512(h); /* round to nearest even, as f32_to_bf16 */
    const __m512i lsb = _mm512_and_si512(_mm512_srli_epi32(u, 16), _mm512_set1_epi32(1));
    u = _mm512_add_epi32(u, _mm512_add_epi32(lsb, _mm512_set1_epi32(0x7FFF)));
    _mm256_mask_storeu_epi16((uint16_t *)dst + at, k, _mm512_cvtepi32_epi16(_mm512_srli_epi32(u, 16)));
}

AVX512 static void cell_avx512(const cell_args *a, int64_t row, int64_t t0, int64_t t1) {
    const int64_t L = a->span, g0 = row * a->g_row;
    float *c = a->c + row * a->c_row;
    for (int64_t t = t0; t < t1; t += 16) {
        const __mmask16 k = t1 - t >= 16 ? (__mmask16)0xFFFF : (__mmask16)((1u << (t1 - t)) - 1u);
        const __m512 i = sigmoid16(load_g16(a, g0 + t, k));
        const __m512 f = sigmoid16(load_g16(a, g0 + L + t, k));
        const __m512 o = sigmoid16(load_g16(a, g0 + 2 * L + t, k));
        const __m512 g = tanh16(load_g16(a, g0 + 3 * L + t, k));
        const __m512 cn = _mm512_fmadd_ps(f, _mm512_maskz_loadu_ps(k, c + t), _mm512_mul_ps(i, g));
        _mm512_mask_storeu_ps(c + t, k, cn);
        const __m512 h = _mm512_mul_ps(o, tanh16(cn));
        store_h16(a, a->h0, row * a->h0_row + t, h, k);
        if (a->h1) store_h16(a, a->h1, row * a->h1_row + t, h, k);
    }
}
#endif

#define CELL_CHUNK 1024 /* values per work unit (a multiple of 16) */

static void cell_unit(const void *ctx, int64_t u) {
    const cell_args *a = (const cell_args *)ctx;
    const int64_t chunks = (a->span + CELL_CHUNK - 1) / CELL_CHUNK;
    const int64_t row = u / chunks, t0 = (u % chunks) * CELL_CHUNK;
    const int64_t t1 = t0 + CELL_CHUNK < a->span ? t0 + CELL_CHUNK : a->span;
#ifdef SAFECHEM_X86
    if (use_avx512) {
        cell_avx512(a, row, t0, t1);
        return;
    }
#endif
    cell_generic(a, row, t0, t1);
}

static PyObject *py_lstm_cell(PyObject *self, PyObject *args) {
    unsigned long long g, c, h0, h1;
    Py_ssize_t rows, span, g_row, c_row, h0_row, h1_row;
    int g_bf16, h_bf16, n_threads;
    (void)self;
    if (!PyArg_ParseTuple(args, "KinnnKnKnKnii", &g, &g_bf16, &rows, &span, &g_row, &c, &c_row,
                          &h0, &h0_row, &h1, &h1_row, &h_bf16, &n_threads))
        return NULL;
    if (rows < 1 || span < 1 || g_row < 4 * span || c_row < span || h0_row < span ||
        (h1 && h1_row < span) || !g || !c || !h0 || n_threads < 1) {
        PyErr_Format(PyExc_ValueError,
                     "lstm_cell: bad layout rows=%zd span=%zd strides g=%zd c=%zd h=%zd,%zd "
                     "threads=%d (each row holds 4 gate segments of span values)",
                     rows, span, g_row, c_row, h0_row, h1_row, n_threads);
        return NULL;
    }
    cell_args a = {(const void *)(uintptr_t)g, (float *)(uintptr_t)c, (void *)(uintptr_t)h0,
                   (void *)(uintptr_t)h1, rows, span, g_row, c_row, h0_row, h1_row, g_bf16 != 0,
                   h_bf16 != 0};
    const int64_t units = rows * ((span + CELL_CHUNK - 1) / CELL_CHUNK);
    /* under ~32k values one thread is faster than waking a team */
    Py_BEGIN_ALLOW_THREADS for_units(cell_unit, &a, units, n_threads, rows * span >= 32768);
    Py_END_ALLOW_THREADS Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- gemv_bf16 */

typedef struct {
    const uint16_t *w, *z;
    uint16_t *out;
    int64_t m_count, rows, k;
} gemv_args;

static void gemv_generic(const gemv_args *a, int64_t m, int64_t r0, int64_t r1) {
    const int64_t K = a->k, R = a->rows;
    const uint16_t *zm = a->z + m * K;
    for (int64_t r = r0; r < r1; ++r) {
        const uint16_t *row = a->w + (m * R + r) * K;
        float part[16] = {0};
        int64_t k = 0;
        for (; k + 16 <= K; k += 16)
            for (int j = 0; j < 16; ++j) part[j] += bf16_to_f32(row[k + j]) * bf16_to_f32(zm[k + j]);
        float acc = 0.0f;
        for (int j = 0; j < 16; ++j) acc += part[j];
        for (; k < K; ++k) acc += bf16_to_f32(row[k]) * bf16_to_f32(zm[k]);
        a->out[m * R + r] = f32_to_bf16(acc);
    }
}

#ifdef SAFECHEM_X86
#define AVX512BF16 __attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16")))

AVX512BF16 static inline __m512bh load_bh(const uint16_t *p, __mmask32 k) {
    return (__m512bh)_mm512_maskz_loadu_epi16(k, p);
}

AVX512BF16 static inline uint16_t round_sum(__m512 acc) {
    return f32_to_bf16(_mm512_reduce_add_ps(acc));
}

AVX512BF16 static void gemv_avx512bf16(const gemv_args *a, int64_t m, int64_t r0, int64_t r1) {
    const int64_t K = a->k, R = a->rows;
    const uint16_t *zm = a->z + m * K;
    uint16_t *om = a->out + m * R;
    for (int64_t r = r0; r < r1; r += 2) { /* two rows, two accumulators each */
        const int two = r + 1 < r1;
        const uint16_t *w0 = a->w + (m * R + r) * K, *w1 = two ? w0 + K : w0;
        __m512 a00 = _mm512_setzero_ps(), a01 = a00, a10 = a00, a11 = a00;
        int64_t k = 0;
        for (; k + 64 <= K; k += 64) {
            const __m512bh z0 = load_bh(zm + k, ~0u), z1 = load_bh(zm + k + 32, ~0u);
            a00 = _mm512_dpbf16_ps(a00, load_bh(w0 + k, ~0u), z0);
            a01 = _mm512_dpbf16_ps(a01, load_bh(w0 + k + 32, ~0u), z1);
            a10 = _mm512_dpbf16_ps(a10, load_bh(w1 + k, ~0u), z0);
            a11 = _mm512_dpbf16_ps(a11, load_bh(w1 + k + 32, ~0u), z1);
        }
        for (; k < K; k += 32) { /* masked loads read zeros past K */
            const __mmask32 mk = K - k >= 32 ? ~0u : (__mmask32)((1u << (K - k)) - 1u);
            const __m512bh z0 = load_bh(zm + k, mk);
            a00 = _mm512_dpbf16_ps(a00, load_bh(w0 + k, mk), z0);
            a10 = _mm512_dpbf16_ps(a10, load_bh(w1 + k, mk), z0);
        }
        om[r] = round_sum(_mm512_add_ps(a00, a01));
        if (two) om[r + 1] = round_sum(_mm512_add_ps(a10, a11));
    }
}
#endif

static void gemv_unit(const void *ctx, int64_t u) {
    const gemv_args *a = (const gemv_args *)ctx;
    int64_t m, r0, r1;
    row_block(u, a->rows, &m, &r0, &r1);
#ifdef SAFECHEM_X86
    if (use_avx512 && have_bf16_dot) {
        gemv_avx512bf16(a, m, r0, r1);
        return;
    }
#endif
    gemv_generic(a, m, r0, r1);
}

static PyObject *py_gemv_bf16(PyObject *self, PyObject *args) {
    unsigned long long w, z, out;
    Py_ssize_t m, rows, k;
    int n_threads;
    (void)self;
    if (!PyArg_ParseTuple(args, "KKKnnni", &w, &z, &out, &m, &rows, &k, &n_threads)) return NULL;
    if (m < 1 || rows < 1 || k < 1 || n_threads < 1) {
        PyErr_Format(PyExc_ValueError, "gemv_bf16: bad sizes M=%zd R=%zd K=%zd threads=%d", m,
                     rows, k, n_threads);
        return NULL;
    }
    gemv_args a = {(const uint16_t *)(uintptr_t)w, (const uint16_t *)(uintptr_t)z,
                   (uint16_t *)(uintptr_t)out, m, rows, k};
    Py_BEGIN_ALLOW_THREADS for_units(gemv_unit, &a, row_units(m, rows), n_threads, 1);
    Py_END_ALLOW_THREADS Py_RETURN_NONE;
}

static PyObject *py_fast_bf16(PyObject *self, PyObject *unused) {
    (void)self;
    (void)unused;
    return PyBool_FromLong(use_avx512 && have_bf16_dot);
}

static PyObject *py_gemm(PyObject *self, PyObject *args) {
    unsigned long long q, scale, bias, z, out;
    Py_ssize_t m, rows, k, n;
    int n_threads;
    (void)self;
    if (!PyArg_ParseTuple(args, "KKKKKnnnni", &q, &scale, &bias, &z, &out, &m, &rows, &k, &n,
                          &n_threads))
        return NULL;
    if (m < 1 || rows < 1 || k < 32 || k % 32 != 0 || n < 1 || n_threads < 1) {
        PyErr_Format(PyExc_ValueError,
                     "gemm_int8: bad sizes M=%zd R=%zd K=%zd N=%zd threads=%d (K must be a "
                     "positive multiple of 32)",
                     m, rows, k, n, n_threads);
        return NULL;
    }
    gemm_args a = {(const int8_t *)(uintptr_t)q, (const float *)(uintptr_t)scale,
                   (const float *)(uintptr_t)bias, (const float *)(uintptr_t)z,
                   (float *)(uintptr_t)out, m, rows, k, n};
    Py_BEGIN_ALLOW_THREADS for_units(gemm_unit, &a, row_units(m, rows), n_threads, 1);
    Py_END_ALLOW_THREADS Py_RETURN_NONE;
}

static PyObject *py_kernel(PyObject *self, PyObject *unused) {
    (void)self;
    (void)unused;
    return PyUnicode_FromString(use_avx512 ? "avx512" : "generic");
}

static PyObject *py_select(PyObject *self, PyObject *args) {
    const char *name;
    (void)self;
    if (!PyArg_ParseTuple(args, "s", &name)) return NULL;
    if (strcmp(name, "generic") == 0) {
        use_avx512 = 0;
    } else if (strcmp(name, "avx512") == 0 && have_avx512) {
        use_avx512 = 1;
    } else {
        PyErr_Format(PyExc_ValueError,
                     "native kernels: inner loop %R is not available here (have: 'generic'%s)",
                     PyTuple_GET_ITEM(args, 0), have_avx512 ? ", 'avx512'" : "");
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"lstm_cell", py_lstm_cell, METH_VARARGS,
     "lstm_cell(g, g_bf16, rows, span, g_row, c, c_row, h0, h0_row, h1, h1_row, h_bf16, "
     "n_threads): the LSTM update in one pass (addresses; h1 = 0: one destination)"},
    {"gemv_bf16", py_gemv_bf16, METH_VARARGS,
     "gemv_bf16(w, z, out, M, R, K, n_threads): out[m,r] = bf16(sum_k w[m,r,k] z[m,k]) "
     "(addresses of C-contiguous bfloat16 buffers)"},
    {"fast_bf16", py_fast_bf16, METH_NOARGS,
     "whether gemv_bf16 runs its AVX512_BF16 loop (else the caller should use its library GEMM)"},
    {"gemm_int8", py_gemm, METH_VARARGS,
     "gemm_int8(q, scale, bias, z, out, M, R, K, N, n_threads): out[m,n,r] = scale[m,r] * "
     "sum_k q[m,r,k] z[m,n,k] + bias[m,r] (addresses of C-contiguous buffers)"},
    {"kernel", py_kernel, METH_NOARGS, "the inner loop in use: 'avx512' or 'generic'"},
    {"select", py_select, METH_VARARGS,
     "select(name): use the inner loop 'generic' or (where the CPU has it) 'avx512'"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native",
                                    "compiled kernels of the bc-rnn-ensemble estimator", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__native(void) {
    pthread_atfork(NULL, NULL, note_fork);
#ifdef SAFECHEM_X86
    __builtin_cpu_init();
    have_avx512 = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
                  __builtin_cpu_supports("avx512vl");
    use_avx512 = have_avx512;
    have_bf16_dot = have_avx512 && __builtin_cpu_supports("avx512bf16");
#endif
    return PyModule_Create(&module);
}
