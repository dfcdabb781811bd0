/* The compiled predict and update of the base estimator's Kalman filter (wbik/core/estimation/kalman.py).
 *
 * Each does what the numpy path of LegKalmanFilter does, on the filter's own arrays, in one call
 * instead of some fifteen numpy calls (each ~1–3 µs on a small array, which is most of a tick's
 * estimator cost). It knows the filter's state and rows (kalman.py's docstring), nothing of robots.
 *
 *   predict(x, P, dt, a, q_base, swing_dt, trust):
 *       p += v dt + ½ a dt² and v += a dt (a None: p += v dt); P ← F P Fᵀ as the p rows, then the p
 *       columns, gaining dt × the v ones; diag(P) += q with q_i = q_base_i, less swing_dt · trust_f
 *       for the coordinates of foot f. The same operations in the same order as numpy's: the same
 *       to the bit.
 *   update(x, P, rel_feet, leg_velocity, trust, heights, ext_p, ext_v, var_r, var_u, var_h, var_ep, var_ev,
 *          min_trust) -> dposv's info:
 *       the rows the numpy path stacks, in its order and with its values: f_i − p = rel_feet[i]
 *       (variance var_r) for every foot; over the stance feet s (trust above min_trust, weights c_s,
 *       w = Σ c_s) the fused velocity v = Σ c_s leg_velocity[s] / w (var_u / w); the stance feet's
 *       heights f_s,z = heights[s] where it is not NaN (var_h / c_s); ext_p and ext_v when given
 *       (var_ep, var_ev). On those rows H (entries 0 and ±1), z and r: HP = H P and
 *       S = HP Hᵀ + diag(r) over the non-zero entries of H (each sum has one or two terms, so these
 *       equal numpy's to the bit), X = S⁻¹ HP by LAPACK's dposv as scipy links it (the routine
 *       scipy.linalg.lapack.dposv calls, on the same column-major S and HP), then x += Xᵀ (z − H x),
 *       P −= Xᵀ HP and P ← (P + Pᵀ)/2. The fused velocity and the two products with Xᵀ are summed
 *       in another order than numpy's BLAS sums them: those agree with numpy's to rounding.
 *       info > 0: S is not positive definite, and x and P are left as they were.
 *
 * Every array must be C-contiguous float64, of matching sizes; a wrong one is a
 * TypeError or ValueError, never a wrong answer. Built with -ffp-contract=off, as step.c.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#include "lapack.h"   /* g_dposv, find_dposv() */

typedef struct {
    Py_buffer b;
    int held;
} Arg;

/* obj as a C-contiguous float64 array of `ndim` dimensions; -1 with an error. */
static int arg(Arg *a, PyObject *obj, int ndim, int writable, const char *what) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &a->b, flags) < 0) return -1;
    a->held = 1;
    if (!a->b.format || strcmp(a->b.format, "d") != 0 || a->b.itemsize != 8 || a->b.ndim != ndim) {
        PyErr_Format(PyExc_TypeError, "kalman kernel: %s must be a C-contiguous %d-D float64 array", what, ndim);
        return -1;
    }
    return 0;
}

static void release(Arg *args, int n) {
    for (int i = 0; i < n; i++)
        if (args[i].held) PyBuffer_Release(&args[i].b);
}

static int check(int ok, const char *text) {
    if (!ok) PyErr_SetString(PyExc_ValueError, text);
    return ok;
}

/* predict(x, P, dt, a, q_base, swing_dt, trust) */
static PyObject *predict(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ox, *oP, *oa, *oq, *ot;
    double dt, swing_dt;
    if (!PyArg_ParseTuple(args, "OOdOOdO", &ox, &oP, &dt, &oa, &oq, &swing_dt, &ot)) return NULL;
    Arg a[5] = {{.held = 0}};
    PyObject *result = NULL;
    if (arg(&a[0], ox, 1, 1, "x") < 0 || arg(&a[1], oP, 2, 1, "P") < 0 ||
        (oa != Py_None && arg(&a[2], oa, 1, 0, "a") < 0) || arg(&a[3], oq, 1, 0, "q_base") < 0 ||
        arg(&a[4], ot, 1, 0, "trust") < 0)
        goto done;
    const Py_ssize_t N = a[0].b.shape[0], nf = a[4].b.shape[0];
    if (!check(N >= 6 && N == 6 + 3 * nf && a[1].b.shape[0] == N && a[1].b.shape[1] == N && a[3].b.shape[0] == N &&
               (oa == Py_None || a[2].b.shape[0] == 3),
               "kalman kernel predict: x (N), P (N × N), q_base (N), trust (n) with N = 6 + 3n, a (3) or None"))
        goto done;
    double *x = a[0].b.buf, *P = a[1].b.buf;
    const double *q = a[3].b.buf, *trust = a[4].b.buf;
    if (oa != Py_None) {
        const double *acc = a[2].b.buf, half = 0.5 * dt * dt;
        for (int i = 0; i < 3; i++) x[i] += x[3 + i] * dt + half * acc[i];
        for (int i = 0; i < 3; i++) x[3 + i] += acc[i] * dt;
    } else {
        for (int i = 0; i < 3; i++) x[i] += x[3 + i] * dt;
    }
    for (int i = 0; i < 3; i++)
        for (Py_ssize_t j = 0; j < N; j++) P[i * N + j] += dt * P[(3 + i) * N + j];
    for (Py_ssize_t i = 0; i < N; i++)
        for (int j = 0; j < 3; j++) P[i * N + j] += dt * P[i * N + 3 + j];
    for (Py_ssize_t i = 0; i < N; i++) P[i * N + i] += i < 6 ? q[i] : q[i] - swing_dt * trust[(i - 6) / 3];
    result = Py_None;
    Py_INCREF(result);
done:
    release(a, 5);
    return result;
}

/* The update on the rows H (m × N, row-major, entries 0 and ±1), their measurements zs and variances
 * rs: 0, dposv's info (> 0: S not positive definite, x and P untouched) or -1 (no memory, error set). */
static int kf_core(double *x, double *P, Py_ssize_t N, const double *H, Py_ssize_t m, const double *zs,
                   const double *rs) {
    /* HP (m × N, row-major), B = HP column-major (dposv's right-hand sides, then X), S column-major,
     * the innovation (m), the step of x (N), and per H row its non-zero columns (at most N) */
    double *work = PyMem_Malloc(((size_t)m * N * 2 + (size_t)m * m + m + N) * sizeof(double) +
                                (size_t)m * (N + 1) * sizeof(int));
    if (!work) {
        PyErr_NoMemory();
        return -1;
    }
    double *HP = work, *B = HP + m * N, *S = B + m * N, *innov = S + m * m, *dx = innov + m;
    int *nzc = (int *)(dx + N), *nzn = nzc + m * N;
    for (Py_ssize_t k = 0; k < m; k++) {
        int c = 0;
        for (Py_ssize_t j = 0; j < N; j++)
            if (H[k * N + j] != 0.0) nzc[k * N + c++] = (int)j;
        nzn[k] = c;
    }
    for (Py_ssize_t k = 0; k < m; k++) {
        const int *cols = nzc + k * N;
        for (Py_ssize_t j = 0; j < N; j++) {
            double s = 0.0;
            for (int t = 0; t < nzn[k]; t++) s += H[k * N + cols[t]] * P[cols[t] * N + j];
            HP[k * N + j] = s;
            B[j * m + k] = s;
        }
    }
    for (Py_ssize_t k = 0; k < m; k++)
        for (Py_ssize_t l = 0; l < m; l++) {
            const int *cols = nzc + l * N;
            double s = 0.0;
            for (int t = 0; t < nzn[l]; t++) s += HP[k * N + cols[t]] * H[l * N + cols[t]];
            S[l * m + k] = s + (k == l ? rs[k] : 0.0);
        }
    int mm = (int)m, nrhs = (int)N, info = 0;
    char uplo = 'U';
    g_dposv(&uplo, &mm, &nrhs, S, &mm, B, &mm, &info);   /* B ← X = S⁻¹ HP (column-major) */
    if (info == 0) {
        for (Py_ssize_t k = 0; k < m; k++) {
            const int *cols = nzc + k * N;
            double hx = 0.0;
            for (int t = 0; t < nzn[k]; t++) hx += H[k * N + cols[t]] * x[cols[t]];
            innov[k] = zs[k] - hx;
        }
        for (Py_ssize_t i = 0; i < N; i++) {
            double s = 0.0;
            for (Py_ssize_t k = 0; k < m; k++) s += B[i * m + k] * innov[k];
            dx[i] = s;
        }
        for (Py_ssize_t i = 0; i < N; i++) x[i] += dx[i];
        for (Py_ssize_t i = 0; i < N; i++) {   /* row i of Xᵀ HP, summed over k in order, j innermost */
            const double *Xi = B + i * m;
            for (Py_ssize_t j = 0; j < N; j++) dx[j] = 0.0;
            for (Py_ssize_t k = 0; k < m; k++) {
                const double xk = Xi[k], *HPk = HP + k * N;
                for (Py_ssize_t j = 0; j < N; j++) dx[j] += xk * HPk[j];
            }
            for (Py_ssize_t j = 0; j < N; j++) P[i * N + j] -= dx[j];
        }
        for (Py_ssize_t i = 0; i < N; i++)
            for (Py_ssize_t j = i + 1; j < N; j++) {
                double s = (P[i * N + j] + P[j * N + i]) * 0.5;
                P[i * N + j] = P[j * N + i] = s;
            }
    }
    PyMem_Free(work);
    return info;
}

/* update(x, P, rel_feet, leg_velocity, trust, heights, ext_p, ext_v, var_r, var_u, var_h, var_ep, var_ev,
 *        min_trust) -> info */
static PyObject *update(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[8];
    double var_r, var_u, var_h, var_ep, var_ev, min_trust;
    if (!PyArg_ParseTuple(args, "OOOOOOOOdddddd", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &var_r,
                          &var_u, &var_h, &var_ep, &var_ev, &min_trust))
        return NULL;
    static const char *names[8] = {"x", "P", "rel_feet", "leg_velocity", "trust", "heights", "external_position",
                                   "external_velocity"};
    static const int dims[8] = {1, 2, 2, 2, 1, 1, 1, 1};
    Arg a[8] = {{.held = 0}};
    PyObject *result = NULL;
    double *rows = NULL;
    for (int i = 0; i < 8; i++)
        if ((i < 6 || o[i] != Py_None) && arg(&a[i], o[i], dims[i], i < 2, names[i]) < 0) goto done;
    const Py_ssize_t N = a[0].b.shape[0], n = a[4].b.shape[0];
    if (!check(N == 6 + 3 * n && a[1].b.shape[0] == N && a[1].b.shape[1] == N && a[2].b.shape[0] == n &&
               a[2].b.shape[1] == 3 && a[3].b.shape[0] == n && a[3].b.shape[1] == 3 && a[5].b.shape[0] == n &&
               (o[6] == Py_None || a[6].b.shape[0] == 3) && (o[7] == Py_None || a[7].b.shape[0] == 3),
               "kalman kernel update: x (N), P (N × N), rel_feet and leg_velocity (n × 3), trust and heights (n) "
               "with N = 6 + 3n, external position and velocity (3) or None"))
        goto done;
    double *x = a[0].b.buf, *P = a[1].b.buf;
    const double *rel = a[2].b.buf, *lv = a[3].b.buf, *trust = a[4].b.buf, *heights = a[5].b.buf;
    const Py_ssize_t M = 4 * n + 9;   /* every row the filter can use */
    rows = PyMem_Malloc((size_t)M * (N + 2) * sizeof(double));
    if (!rows) {
        PyErr_NoMemory();
        goto done;
    }
    double *H = rows, *zs = H + M * N, *rs = zs + M;
    memset(H, 0, (size_t)M * N * sizeof(double));
    /* the rows in the numpy path's order: f_i − p of every foot; the fused stance velocity; the
     * stance feet's heights; the external position; the external velocity */
    Py_ssize_t m = 0;
    for (Py_ssize_t k = 0; k < 3 * n; k++, m++) {
        H[m * N + k % 3] = -1.0;
        H[m * N + 6 + k] = 1.0;
        zs[m] = rel[k];
        rs[m] = var_r;
    }
    int stance = 0;
    double w = 0.0, v[3] = {0.0, 0.0, 0.0};
    for (Py_ssize_t i = 0; i < n; i++)
        if (trust[i] > min_trust) {
            stance++;
            w += trust[i];
        }
    if (stance) {
        for (Py_ssize_t i = 0; i < n; i++)
            if (trust[i] > min_trust)
                for (int j = 0; j < 3; j++) v[j] += trust[i] * lv[i * 3 + j];
        for (int j = 0; j < 3; j++, m++) {
            H[m * N + 3 + j] = 1.0;
            zs[m] = v[j] / w;
            rs[m] = var_u / w;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            if (trust[i] > min_trust && heights[i] == heights[i]) {   /* a height (NaN: none) */
                H[m * N + 6 + 3 * i + 2] = 1.0;
                zs[m] = heights[i];
                rs[m] = var_h / trust[i];
                m++;
            }
    }
    for (int e = 0; e < 2; e++) {
        if (o[6 + e] == Py_None) continue;
        const double *ext = a[6 + e].b.buf;
        for (int j = 0; j < 3; j++, m++) {
            H[m * N + 3 * e + j] = 1.0;
            zs[m] = ext[j];
            rs[m] = e ? var_ev : var_ep;
        }
    }
    int info = kf_core(x, P, N, H, m, zs, rs);
    if (info >= 0) result = PyLong_FromLong(info);
done:
    PyMem_Free(rows);
    release(a, 8);
    return result;
}

static PyMethodDef methods[] = {
    {"predict", predict, METH_VARARGS, "predict(x, P, dt, a, q_base, swing_dt, trust): the filter's prediction, in place."},
    {"update", update, METH_VARARGS, "update(x, P, rel_feet, leg_velocity, trust, heights, ext_p, ext_v, var_r, var_u, "
     "var_h, var_ep, var_ev, min_trust) -> dposv's info: the filter's update, in place."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kalman", "The compiled predict and update of the base estimator's filter (see kalman.c).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kalman(void) {
    if (find_dposv() < 0) return NULL;
    return PyModule_Create(&module);
}
