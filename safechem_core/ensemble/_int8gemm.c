/* The int8-weight GEMM of the estimator's "int8" precision (safechem_core/ensemble/int8.py).
 *
 *   out[m, n, r] = scale[m, r] * sum_k q[m, r, k] * z[m, n, k] + bias[m, r]
 *
 * q (M, R, K) int8, scale and bias (M, R) float32, z (M, N, K) float32, out (M, N, R) float32,
 * all C-contiguous, K a multiple of 32. Every product q * z is exact in float32 and the sums
 * accumulate in float32. At N = 1 (one env, a robot) the step is one pass over the weights, so
 * int8 weights halve the bytes of bfloat16; the AVX-512 loop converts each 16 weights to
 * float32 once and uses them for up to 4 envs. The rows are shared out over OpenMP threads
 * (`n_threads`, the caller's torch thread count) with the GIL released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define SAFECHEM_X86 1
#endif

#define ROW_BLOCK 32 /* rows per work unit shared out to the threads */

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
__attribute__((target("avx512f,avx512bw"))) static inline __m512 load_q16(const int8_t *p) {
    return _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(_mm_loadu_si128((const __m128i *)p)));
}

__attribute__((target("avx512f,avx512bw"))) static void rows_avx512(const gemm_args *a,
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

static int use_avx512 = 0, have_avx512 = 0;

static void run(const gemm_args *a, int n_threads) {
    const int64_t blocks = (a->rows + ROW_BLOCK - 1) / ROW_BLOCK;
    const int64_t units = a->m_count * blocks;
#ifdef _OPENMP
#pragma omp parallel for schedule(static) num_threads(n_threads)
#endif
    for (int64_t u = 0; u < units; ++u) {
        const int64_t m = u / blocks, r0 = (u % blocks) * ROW_BLOCK;
        const int64_t r1 = r0 + ROW_BLOCK < a->rows ? r0 + ROW_BLOCK : a->rows;
#ifdef SAFECHEM_X86
        if (use_avx512) {
            rows_avx512(a, m, r0, r1);
            continue;
        }
#endif
        rows_generic(a, m, r0, r1);
    }
    (void)n_threads;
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
                     "int8 gemm: bad sizes M=%zd R=%zd K=%zd N=%zd threads=%d (K must be a "
                     "positive multiple of 32)",
                     m, rows, k, n, n_threads);
        return NULL;
    }
    gemm_args a = {(const int8_t *)(uintptr_t)q, (const float *)(uintptr_t)scale,
                   (const float *)(uintptr_t)bias, (const float *)(uintptr_t)z,
                   (float *)(uintptr_t)out, m, rows, k, n};
    Py_BEGIN_ALLOW_THREADS run(&a, n_threads);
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
                     "int8 gemm: inner loop %R is not available here (have: 'generic'%s)",
                     PyTuple_GET_ITEM(args, 0), have_avx512 ? ", 'avx512'" : "");
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"gemm", py_gemm, METH_VARARGS,
     "gemm(q, scale, bias, z, out, M, R, K, N, n_threads): out[m,n,r] = scale[m,r] * "
     "sum_k q[m,r,k] z[m,n,k] + bias[m,r] (addresses of C-contiguous buffers)"},
    {"kernel", py_kernel, METH_NOARGS, "the inner loop in use: 'avx512' or 'generic'"},
    {"select", py_select, METH_VARARGS,
     "select(name): use the inner loop 'generic' or (where the CPU has it) 'avx512'"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_int8gemm",
                                    "int8-weight GEMM for the bc-rnn-ensemble estimator", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__int8gemm(void) {
#ifdef SAFECHEM_X86
    __builtin_cpu_init();
    have_avx512 = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw");
    use_avx512 = have_avx512;
#endif
    return PyModule_Create(&module);
}
