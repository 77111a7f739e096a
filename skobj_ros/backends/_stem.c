/*
 * skobj_ros._stem: PC3D's stem (a 1 x KH x KW convolution, bias, ReLU and a
 * 1 x PH x PW max pool, stride 1) computed from the nonzero input values only.
 *
 * Why: a PoseConv3D window is a stack of Gaussian heatmaps, about 0.5 % of
 * its values nonzero, and the stem is a third of the network's
 * multiply-adds.  A dense convolution multiplies every zero; scattering
 * each nonzero value times the flipped kernel into a per-frame accumulator
 * does ~1/100 of the work and gives the same sums in another order.  The
 * pool, bias and ReLU run on the accumulator while it is in the cache
 * (max(a + b, c + b) = max(a, c) + b and ReLU commutes with max).
 *
 * The caller (skobj_ros/sparse_stem.py) checks shapes, dtypes and
 * contiguity and passes raw addresses; this file trusts them.  The work is
 * split by frames over OpenMP threads, with the GIL released.  Built with
 * -fopenmp, this module needs libgomp.so.1, and torch (imported first, by
 * sparse_stem.py) has already loaded its own copy under that name, so the
 * dynamic loader hands us torch's runtime and its thread pool: the threads
 * that run oneDNN's convolutions, spinning between ops, run these frames
 * too, instead of contending with a second set of threads for the cores.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifdef _OPENMP
#include <omp.h>
#endif

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
/* One build runs everywhere and still uses AVX-512 / AVX2 where the CPU has them. */
#define MULTIVERSION __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define MULTIVERSION
#endif

typedef struct {
    const float *x;          /* [C, T, H, W] */
    int C, T, H, W;
    const float *w;          /* [C, KH, KW, O], flipped in KH and KW */
    int KH, KW, O;
    const float *bias;       /* [O] */
    int PH, PW;
    void *out;               /* [t1 - t0, H, W, O], float32 or bfloat16 bits */
    int bf16;
    int t_first, t0, t1;     /* out holds frames from t_first; this job does [t0, t1) */
    int failed;
} job_t;

static inline __attribute__((always_inline))
void frame_impl(const job_t *j, int t, float *restrict acc, float *restrict line,
                float *restrict res, const float *restrict brow, const int O)
{
    const int C = j->C, H = j->H, W = j->W, KH = j->KH, KW = j->KW;
    const int AW = W + KW - 1, AH = H + KH - 1;
    const int ph = KH / 2, pw = KW / 2;
    const int seg = KW * O;
    memset(acc, 0, (size_t)AH * AW * O * sizeof(float));
    for (int c = 0; c < C; c++) {
        const float *plane = j->x + ((size_t)c * j->T + t) * H * W;
        const float *wc = j->w + (size_t)c * KH * seg;
        for (int y = 0; y < H; y++) {
            const float *row = plane + (size_t)y * W;
            const uint32_t *bits = (const uint32_t *)row;
            uint32_t any = 0;
            for (int x = 0; x < W; x++)
                any |= bits[x] & 0x7fffffffu;
            if (!any)
                continue;
            for (int x = 0; x < W; x++) {
                const float v = row[x];
                if (v == 0.0f)
                    continue;
                /* input (y, x) reaches accumulator rows y .. y + KH - 1, columns x .. x + KW - 1 */
                for (int i = 0; i < KH; i++) {
                    float *restrict d = acc + ((size_t)(y + i) * AW + x) * O;
                    const float *restrict s = wc + (size_t)i * seg;
                    for (int n = 0; n < seg; n++)
                        d[n] += v * s[n];
                }
            }
        }
    }
    /* Max pool over the valid conv outputs (padding never wins a max of
     * values that are >= 0 after the ReLU), then bias and ReLU, then store. */
    const int qh = j->PH / 2, qw = j->PW / 2;
    const int WO = W * O;
    const size_t frame_off = (size_t)(t - j->t_first) * H * WO;
    for (int y = 0; y < H; y++) {
        const int a0 = y - qh < 0 ? 0 : y - qh, b0 = y + qh >= H ? H - 1 : y + qh;
        const float *restrict first = acc + ((size_t)(a0 + ph) * AW + pw) * O;
        for (int n = 0; n < WO; n++)
            line[n] = first[n];
        for (int yy = a0 + 1; yy <= b0; yy++) {
            const float *restrict s = acc + ((size_t)(yy + ph) * AW + pw) * O;
            for (int n = 0; n < WO; n++)
                line[n] = s[n] > line[n] ? s[n] : line[n];
        }
        for (int n = 0; n < WO; n++)
            res[n] = line[n];
        for (int k = 1; k <= qw; k++) {
            const int sh = k * O;
            for (int n = 0; n < WO - sh; n++)
                res[n] = line[n + sh] > res[n] ? line[n + sh] : res[n];
            for (int n = sh; n < WO; n++)
                res[n] = line[n - sh] > res[n] ? line[n - sh] : res[n];
        }
        if (j->bf16) {
            uint16_t *restrict dh = (uint16_t *)j->out + frame_off + (size_t)y * WO;
            for (int n = 0; n < WO; n++) {
                float v = res[n] + brow[n];
                v = v > 0.0f ? v : 0.0f;
                uint32_t u;
                memcpy(&u, &v, sizeof u);
                u += 0x7fffu + ((u >> 16) & 1u);   /* round to nearest even, as torch does */
                dh[n] = (uint16_t)(u >> 16);
            }
        } else {
            float *restrict df = (float *)j->out + frame_off + (size_t)y * WO;
            for (int n = 0; n < WO; n++) {
                const float v = res[n] + brow[n];
                df[n] = v > 0.0f ? v : 0.0f;
            }
        }
    }
}

MULTIVERSION
static void frame(const job_t *j, int t, float *acc, float *line, float *res, const float *brow)
{
    if (j->O == 32)   /* PC3D's stem width: a constant trip count vectorizes fully */
        frame_impl(j, t, acc, line, res, brow, 32);
    else
        frame_impl(j, t, acc, line, res, brow, j->O);
}

/* Per-thread scratch, kept between calls: the OpenMP pool's threads live as long as the
 * process, and a fresh ~0.5 MB block per chunk of frames would be fresh pages to fault in. */
static __thread float *scratch_buf = NULL;
static __thread size_t scratch_len = 0;

static float *scratch(size_t floats)
{
    if (floats > scratch_len) {
        float *grown = realloc(scratch_buf, floats * sizeof(float));
        if (grown == NULL)
            return NULL;
        scratch_buf = grown;
        scratch_len = floats;
    }
    return scratch_buf;
}

static void run_job(job_t *j)
{
    const size_t WO = (size_t)j->W * j->O;
    const size_t acc_len = (size_t)(j->H + j->KH - 1) * (j->W + j->KW - 1) * j->O;
    float *acc = scratch(acc_len + 3 * WO);
    if (acc == NULL) {
        j->failed = 1;
        return;
    }
    float *line = acc + acc_len, *res = line + WO, *brow = res + WO;
    for (size_t n = 0; n < WO; n++)
        brow[n] = j->bias[n % (size_t)j->O];
    for (int t = j->t0; t < j->t1; t++)
        frame(j, t, acc, line, res, brow);
}

MULTIVERSION
static Py_ssize_t count_range(const float *x, int C, int T, int HW, int t0, int t1)
{
    Py_ssize_t total = 0;
    for (int c = 0; c < C; c++) {
        const uint32_t *bits = (const uint32_t *)(x + ((size_t)c * T + t0) * HW);
        const size_t n = (size_t)(t1 - t0) * HW;
        uint32_t count = 0;
        for (size_t i = 0; i < n; i++)
            count += (bits[i] & 0x7fffffffu) != 0;
        total += count;
    }
    return total;
}

static int parse_dims(int C, int T, int H, int W, int t0, int t1)
{
    if (C < 1 || T < 1 || H < 1 || W < 1 || t0 < 0 || t1 > T || t0 >= t1) {
        PyErr_Format(PyExc_ValueError, "bad window dims C=%d T=%d H=%d W=%d frames [%d, %d)",
                     C, T, H, W, t0, t1);
        return 0;
    }
    return 1;
}

static PyObject *py_count_nonzero(PyObject *self, PyObject *args)
{
    unsigned long long x;
    int C, T, H, W, t0, t1;
    (void)self;
    if (!PyArg_ParseTuple(args, "Kiiiiii", &x, &C, &T, &H, &W, &t0, &t1))
        return NULL;
    if (!parse_dims(C, T, H, W, t0, t1))
        return NULL;
    Py_ssize_t n;
    Py_BEGIN_ALLOW_THREADS
    n = count_range((const float *)(uintptr_t)x, C, T, H * W, t0, t1);
    Py_END_ALLOW_THREADS
    return PyLong_FromSsize_t(n);
}

static PyObject *py_stem_pool(PyObject *self, PyObject *args)
{
    unsigned long long x, w, bias, out;
    int C, T, H, W, t0, t1, KH, KW, O, PH, PW, bf16, threads;
    (void)self;
    if (!PyArg_ParseTuple(args, "KiiiiiiKiiiKiiKpi", &x, &C, &T, &H, &W, &t0, &t1, &w, &KH, &KW,
                          &O, &bias, &PH, &PW, &out, &bf16, &threads))
        return NULL;
    if (!parse_dims(C, T, H, W, t0, t1))
        return NULL;
    if (KH < 1 || KW < 1 || PH < 1 || PW < 1 || !(KH & KW & PH & PW & 1) || O < 1 || O > 4096) {
        PyErr_Format(PyExc_ValueError, "kernel %dx%d, pool %dx%d (odd sizes) and %d output "
                     "channels (1..4096) expected", KH, KW, PH, PW, O);
        return NULL;
    }
    if (threads < 1)
        threads = 1;
    const int frames = t1 - t0;
    if (threads > frames)
        threads = frames;
    job_t job = {(const float *)(uintptr_t)x, C, T, H, W, (const float *)(uintptr_t)w,
                 KH, KW, O, (const float *)(uintptr_t)bias, PH, PW,
                 (void *)(uintptr_t)out, bf16, t0, t0, t1, 0};
    int failed = 0;
    Py_BEGIN_ALLOW_THREADS
#ifdef _OPENMP
    /* torch's own OpenMP pool (see the header): its threads, not new ones. */
#pragma omp parallel num_threads(threads) reduction(|:failed)
    {
        job_t mine = job;
        const int k = omp_get_thread_num(), n = omp_get_num_threads();
        mine.t0 = t0 + frames * k / n;
        mine.t1 = t0 + frames * (k + 1) / n;
        run_job(&mine);
        failed |= mine.failed;
    }
#else
    run_job(&job);
    failed = job.failed;
#endif
    Py_END_ALLOW_THREADS
    if (failed)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"count_nonzero", py_count_nonzero, METH_VARARGS,
     "count_nonzero(x, C, T, H, W, t0, t1): nonzero values of frames [t0, t1) of a "
     "float32 [C, T, H, W] buffer at address x."},
    {"stem_pool", py_stem_pool, METH_VARARGS,
     "stem_pool(x, C, T, H, W, t0, t1, w, KH, KW, O, bias, PH, PW, out, bf16, threads): "
     "conv + bias + ReLU + max pool of frames [t0, t1) into out [t1 - t0, H, W, O]."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_stem",
    "Sparse PC3D stem kernels; use skobj_ros.sparse_stem, which checks the arguments.",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__stem(void)
{
    return PyModule_Create(&module);
}
