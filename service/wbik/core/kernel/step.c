/* The compiled part of one IK step: the rows of frame and posture tasks, the weighted cost matrix
 * M = (w·Je)ᵀ(w·Je) and the Cholesky solve of the unconstrained minimiser, in one call each.
 *
 * It does exactly what the numpy path of wbik.core.builder does, on the same buffers (every array
 * is handed over once, when the kernel is made, and held for its lifetime), so that a step costs
 * one call from Python instead of some thirty. It knows nothing of tasks or robots: the Python side
 * (wbik/core/kernel/__init__.py) checks every array and lays the segments out.
 *
 *   frame segment:   J (6 × nv) = the frame's LOCAL_WORLD_ALIGNED Jacobian from pinocchio's world
 *                    joint Jacobians data.J over the columns that support the frame's joint,
 *                    e[0:3] = target − p (the frame origin p from data.oMf); shaped (shape()):
 *                    e ← gain·e, then e[0:n] += feedforward[0:n] (the task's gain and its
 *                    feedforward of n rows, read from the filler's arrays at each call);
 *   posture segment: e = ref − q[idx];
 *   product:         WJe = Je ∘ w (row by row), M = WJeᵀ WJe summed row by row over the non-zero
 *                    entries of each weighted row (the rows of a frame task touch a leg's columns
 *                    and the base's, the damping rows one column);
 *   box segment:     a joint position limit's box on the step, lb_v = max(lb_v, min(q_min − q_j, 0)),
 *                    ub_v = min(ub_v, max(q_max − q_j, 0)), and whether q_j + Δq_j stays within
 *                    [q_min, q_max] (|q_j + Δq_j − mid| − half ≤ 0);
 *   speed segment:   a joint velocity limit's box, lb_v = max(lb_v, −s_j), ub_v = min(ub_v, s_j) with
 *                    s_j = v_max·dt, and whether |Δq_j| ≤ s_j;
 *   solve:           x = P⁻¹ (−c) by LAPACK's dposv (scipy's, from its cython_lapack capsule), P and −c
 *                    being M's leading nv × nv block and its last column, then the box and speed
 *                    segments' check of x.
 *
 * A function besides: refine_box, the exact refinement of an iterative backend's answer to a QP whose only
 * constraints are a box (wbik/core/backends/refine.py has the method and its numpy form for every QP).
 *
 * Built with -ffp-contract=off: no fused multiply-add, so the frame rows are the same to the bit as
 * pinocchio's getFrameJacobian.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#include "lapack.h"   /* g_dposv, find_dposv() */

typedef struct {          /* a strided view of doubles (strides in elements) */
    double *p;
    Py_ssize_t n0, n1, s0, s1;
} View;

typedef struct {
    const double *trans, *target;
    const double *gain, *ff, *nff;   /* the task's gain (1), feedforward (6) and its row count (1: 0, 3 or 6) */
    int *cols;
    int ncols;
    View J, e;
} FrameSeg;

typedef struct {
    int *idx;
    int n;
    const double *ref;
    View e;
} PostureSeg;

typedef struct {
    int *iq, *iv;
    int n;
    const double *qmin, *qmax, *mid, *half;
} BoxSeg;

typedef struct {
    int *iv;
    int n;
    const double *step;   /* v_max·dt per joint, rewritten in place when dt changes */
} SpeedSeg;

typedef struct {
    PyObject_HEAD
    Py_buffer *bufs;
    int nbufs, capbufs;
    const double *Jw;     /* data.J: 6 × nv, column-major */
    int nv;
    FrameSeg *frames;
    int nframes;
    PostureSeg *postures;
    int npostures;
    BoxSeg *boxes;
    int nboxes;
    SpeedSeg *speeds;
    int nspeeds;
    double *lb, *ub;      /* the builder's box (nv each) */
    double *Je, *w, *WJe, *M, *x;
    int m, n;             /* Je, WJe: m × n (C order, n = nv + 1); M: n × n */
    double *A;            /* dposv's scratch: nv × nv */
    int *nz;              /* the non-zero columns of one weighted row */
    int ready;            /* set by a successful __init__ only */
} Kernel;

static void kernel_free(Kernel *k) {
    for (int i = 0; i < k->nbufs; i++) PyBuffer_Release(&k->bufs[i]);
    PyMem_Free(k->bufs);
    k->bufs = NULL;
    k->nbufs = k->capbufs = 0;
    for (int i = 0; i < k->nframes; i++) PyMem_Free(k->frames[i].cols);
    for (int i = 0; i < k->npostures; i++) PyMem_Free(k->postures[i].idx);
    for (int i = 0; i < k->nboxes; i++) {
        PyMem_Free(k->boxes[i].iq);
        PyMem_Free(k->boxes[i].iv);
    }
    for (int i = 0; i < k->nspeeds; i++) PyMem_Free(k->speeds[i].iv);
    PyMem_Free(k->frames);
    PyMem_Free(k->postures);
    PyMem_Free(k->boxes);
    PyMem_Free(k->speeds);
    k->boxes = NULL;
    k->speeds = NULL;
    k->nboxes = k->nspeeds = 0;
    PyMem_Free(k->A);
    PyMem_Free(k->nz);
    k->frames = NULL;
    k->postures = NULL;
    k->A = NULL;
    k->nz = NULL;
    k->nframes = k->npostures = 0;
    k->Jw = NULL;
    k->Je = k->w = k->WJe = k->M = k->x = k->lb = k->ub = NULL;
    k->nv = k->m = k->n = 0;
    k->ready = 0;
}

static void Kernel_dealloc(Kernel *k) {
    kernel_free(k);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

/* A strided 1-D or 2-D float64 view of obj, its buffer in *b (released by the caller), or -1. */
static int view_of(PyObject *obj, Py_buffer *b, int ndim, int writable, View *v, const char *what) {
    int flags = PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, b, flags) < 0) return -1;
    if (b->itemsize != 8 || !b->format || strcmp(b->format, "d") != 0 || b->ndim != ndim || b->strides[0] % 8 ||
        (ndim > 1 && b->strides[1] % 8)) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_TypeError, "kernel: %s must be a %d-D float64 array", what, ndim);
        return -1;
    }
    v->p = (double *)b->buf;
    v->n0 = b->shape[0];
    v->n1 = ndim > 1 ? b->shape[1] : 1;
    v->s0 = b->strides[0] / 8;
    v->s1 = ndim > 1 ? b->strides[1] / 8 : 0;
    return 0;
}

/* view_of, the buffer held by the kernel until it is freed. */
static int take(Kernel *k, PyObject *obj, int ndim, int writable, View *v, const char *what) {
    if (k->nbufs == k->capbufs) {
        int cap = k->capbufs ? 2 * k->capbufs : 16;
        Py_buffer *b = PyMem_Realloc(k->bufs, (size_t)cap * sizeof(Py_buffer));
        if (!b) { PyErr_NoMemory(); return -1; }
        k->bufs = b;
        k->capbufs = cap;
    }
    if (view_of(obj, &k->bufs[k->nbufs], ndim, writable, v, what) < 0) return -1;
    k->nbufs++;
    return 0;
}

static int take_contiguous(Kernel *k, PyObject *obj, int ndim, Py_ssize_t n0, Py_ssize_t n1, double **p,
                           const char *what) {
    View v;
    if (take(k, obj, ndim, 1, &v, what) < 0) return -1;
    if (v.n0 != n0 || (ndim > 1 && v.n1 != n1) || (ndim > 1 && (v.s1 != 1 || v.s0 != n1)) || (ndim == 1 && v.s0 != 1)) {
        PyErr_Format(PyExc_ValueError, "kernel: %s must be C-contiguous of shape (%zd, %zd)", what, n0, n1);
        return -1;
    }
    *p = v.p;
    return 0;
}

static int *int_list(PyObject *seq, int *n, int bound, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return NULL;
    Py_ssize_t len = PySequence_Fast_GET_SIZE(fast);
    int *out = PyMem_Malloc((size_t)(len ? len : 1) * sizeof(int));
    if (!out) { Py_DECREF(fast); PyErr_NoMemory(); return NULL; }
    for (Py_ssize_t i = 0; i < len; i++) {
        long v = PyLong_AsLong(PySequence_Fast_GET_ITEM(fast, i));
        if (v == -1 && PyErr_Occurred()) { PyMem_Free(out); Py_DECREF(fast); return NULL; }
        if (v < 0 || v >= bound) {
            PyErr_Format(PyExc_ValueError, "kernel: %s index %ld out of range [0, %d)", what, v, bound);
            PyMem_Free(out);
            Py_DECREF(fast);
            return NULL;
        }
        out[i] = (int)v;
    }
    *n = (int)len;
    Py_DECREF(fast);
    return out;
}

/* Kernel(Jw, frames, postures, boxes, Je, w, WJe, M, x, lb, ub, nq)
 *   frames:   [(translation (3,), target (3,), support columns, J view (6, nv), e view (6,)), ...]
 *   postures: [(q indices, ref (n,), e view (n,)), ...]
 *   boxes:    [(q indices, v indices, q_min (n,), q_max (n,), mid (n,), half (n,)), ...] */
static int Kernel_init(Kernel *k, PyObject *args, PyObject *kw) {
    PyObject *Jw, *frames, *postures, *boxes, *speeds, *Je, *w, *WJe, *M, *x, *lb, *ub;
    int nq;
    (void)kw;
    kernel_free(k);
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOi", &Jw, &frames, &postures, &boxes, &speeds, &Je, &w, &WJe, &M, &x, &lb,
                          &ub, &nq))
        return -1;
    View vj;
    if (take(k, Jw, 2, 0, &vj, "Jw") < 0) return -1;
    if (vj.n0 != 6 || vj.s0 != 1 || vj.s1 != 6) {
        PyErr_SetString(PyExc_ValueError, "kernel: Jw must be pinocchio's data.J (6 × nv, column-major)");
        return -1;
    }
    k->Jw = vj.p;
    int nv = k->nv = (int)vj.n1;
    View vje;
    if (take(k, Je, 2, 1, &vje, "Je") < 0) return -1;
    k->m = (int)vje.n0;
    k->n = (int)vje.n1;
    if (k->n != nv + 1) {
        PyErr_SetString(PyExc_ValueError, "kernel: Je must have nv + 1 columns");
        return -1;
    }
    if (take_contiguous(k, Je, 2, k->m, k->n, &k->Je, "Je") < 0) return -1;
    if (take_contiguous(k, w, 1, k->m, 1, &k->w, "w") < 0) return -1;
    if (take_contiguous(k, WJe, 2, k->m, k->n, &k->WJe, "WJe") < 0) return -1;
    if (take_contiguous(k, M, 2, k->n, k->n, &k->M, "M") < 0) return -1;
    if (take_contiguous(k, x, 1, nv, 1, &k->x, "x") < 0) return -1;
    if (take_contiguous(k, lb, 1, nv, 1, &k->lb, "lb") < 0) return -1;
    if (take_contiguous(k, ub, 1, nv, 1, &k->ub, "ub") < 0) return -1;

    k->A = PyMem_Malloc((size_t)nv * nv * sizeof(double));
    k->nz = PyMem_Malloc((size_t)k->n * sizeof(int));
    if (!k->A || !k->nz) { PyErr_NoMemory(); return -1; }

    PyObject *ff = PySequence_Fast(frames, "kernel: frames must be a sequence");
    if (!ff) return -1;
    Py_ssize_t nf = PySequence_Fast_GET_SIZE(ff);
    k->frames = PyMem_Calloc((size_t)(nf ? nf : 1), sizeof(FrameSeg));
    if (!k->frames) { Py_DECREF(ff); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < nf; i++) {
        PyObject *t, *g, *cols, *J, *e, *gain, *fwd, *nfwd;
        FrameSeg *s = &k->frames[i];
        View vt, vg, vgain, vff, vn;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(ff, i), "OOOOOOOO", &t, &g, &cols, &J, &e, &gain, &fwd, &nfwd) ||
            take(k, t, 1, 0, &vt, "translation") < 0 || take(k, g, 1, 0, &vg, "target") < 0 ||
            take(k, J, 2, 1, &s->J, "frame J") < 0 || take(k, e, 1, 1, &s->e, "frame e") < 0 ||
            take(k, gain, 1, 0, &vgain, "gain") < 0 || take(k, fwd, 1, 0, &vff, "feedforward") < 0 ||
            take(k, nfwd, 1, 0, &vn, "feedforward rows") < 0) {
            Py_DECREF(ff);
            return -1;
        }
        k->nframes = (int)i + 1;
        if (vt.n0 != 3 || vt.s0 != 1 || vg.n0 != 3 || vg.s0 != 1 || s->J.n0 != 6 || s->J.n1 != nv || s->e.n0 != 6 ||
            vgain.n0 != 1 || vff.n0 != 6 || vff.s0 != 1 || vn.n0 != 1) {
            Py_DECREF(ff);
            PyErr_SetString(PyExc_ValueError, "kernel: a frame segment has the wrong shapes");
            return -1;
        }
        s->trans = vt.p;
        s->target = vg.p;
        s->gain = vgain.p;
        s->ff = vff.p;
        s->nff = vn.p;
        s->cols = int_list(cols, &s->ncols, nv, "support column");
        if (!s->cols) { Py_DECREF(ff); return -1; }
    }
    Py_DECREF(ff);

    PyObject *pp = PySequence_Fast(postures, "kernel: postures must be a sequence");
    if (!pp) return -1;
    Py_ssize_t np_ = PySequence_Fast_GET_SIZE(pp);
    k->postures = PyMem_Calloc((size_t)(np_ ? np_ : 1), sizeof(PostureSeg));
    if (!k->postures) { Py_DECREF(pp); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < np_; i++) {
        PyObject *idx, *ref, *e;
        PostureSeg *s = &k->postures[i];
        View vr;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(pp, i), "OOO", &idx, &ref, &e) ||
            take(k, ref, 1, 0, &vr, "posture ref") < 0 || take(k, e, 1, 1, &s->e, "posture e") < 0) {
            Py_DECREF(pp);
            return -1;
        }
        k->npostures = (int)i + 1;
        s->idx = int_list(idx, &s->n, nq, "posture q");
        if (!s->idx) { Py_DECREF(pp); return -1; }
        if (vr.n0 != s->n || vr.s0 != 1 || s->e.n0 != s->n) {
            Py_DECREF(pp);
            PyErr_SetString(PyExc_ValueError, "kernel: a posture segment has the wrong shapes");
            return -1;
        }
        s->ref = vr.p;
    }
    Py_DECREF(pp);

    PyObject *bb = PySequence_Fast(boxes, "kernel: boxes must be a sequence");
    if (!bb) return -1;
    Py_ssize_t nb = PySequence_Fast_GET_SIZE(bb);
    k->boxes = PyMem_Calloc((size_t)(nb ? nb : 1), sizeof(BoxSeg));
    if (!k->boxes) { Py_DECREF(bb); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < nb; i++) {
        PyObject *iq, *iv, *a[4];
        View v[4];
        BoxSeg *s = &k->boxes[i];
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(bb, i), "OOOOOO", &iq, &iv, &a[0], &a[1], &a[2], &a[3])) {
            Py_DECREF(bb);
            return -1;
        }
        k->nboxes = (int)i + 1;
        int n2 = 0;
        s->iq = int_list(iq, &s->n, nq, "box q");
        s->iv = s->iq ? int_list(iv, &n2, nv, "box v") : NULL;
        if (!s->iv) { Py_DECREF(bb); return -1; }
        for (int j = 0; j < 4; j++) {
            if (take(k, a[j], 1, 0, &v[j], "box bound") < 0) { Py_DECREF(bb); return -1; }
            if (v[j].n0 != s->n || v[j].s0 != 1 || n2 != s->n) {
                Py_DECREF(bb);
                PyErr_SetString(PyExc_ValueError, "kernel: a box segment has the wrong shapes");
                return -1;
            }
        }
        s->qmin = v[0].p;
        s->qmax = v[1].p;
        s->mid = v[2].p;
        s->half = v[3].p;
    }
    Py_DECREF(bb);

    PyObject *sp = PySequence_Fast(speeds, "kernel: speeds must be a sequence");
    if (!sp) return -1;
    Py_ssize_t ns = PySequence_Fast_GET_SIZE(sp);
    k->speeds = PyMem_Calloc((size_t)(ns ? ns : 1), sizeof(SpeedSeg));
    if (!k->speeds) { Py_DECREF(sp); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < ns; i++) {
        PyObject *iv, *step;
        View v;
        SpeedSeg *s = &k->speeds[i];
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(sp, i), "OO", &iv, &step)) {
            Py_DECREF(sp);
            return -1;
        }
        k->nspeeds = (int)i + 1;
        s->iv = int_list(iv, &s->n, nv, "speed v");
        if (!s->iv || take(k, step, 1, 0, &v, "speed step") < 0) { Py_DECREF(sp); return -1; }
        if (v.n0 != s->n || v.s0 != 1) {
            Py_DECREF(sp);
            PyErr_SetString(PyExc_ValueError, "kernel: a speed segment has the wrong shapes");
            return -1;
        }
        s->step = v.p;
    }
    Py_DECREF(sp);
    k->ready = 1;
    return 0;
}

static int ready(const Kernel *k) {
    if (k->ready) return 1;
    PyErr_SetString(PyExc_RuntimeError, "kernel: not initialised (its __init__ failed or never ran)");
    return 0;
}

/* q's elements and stride, or NULL with an error set (the buffer is released by the caller). */
static const double *q_view(PyObject *q, Py_buffer *b, Py_ssize_t *qs, Py_ssize_t *nq) {
    View v;
    if (view_of(q, b, 1, 0, &v, "q") < 0) return NULL;
    *qs = v.s0;
    *nq = v.n0;
    return v.p;
}

static int boxes_fit(const Kernel *k, Py_ssize_t nq) {
    for (int g = 0; g < k->nboxes; g++)
        for (int i = 0; i < k->boxes[g].n; i++)
            if (k->boxes[g].iq[i] >= nq) {
                PyErr_SetString(PyExc_ValueError, "kernel: q is shorter than the robot's configuration");
                return 0;
            }
    return 1;
}

/* numpy's minimum and maximum: a NaN on either side is the result */
static double np_min(double a, double b) { return a != a ? a : (b != b ? b : (a < b ? a : b)); }
static double np_max(double a, double b) { return a != a ? a : (b != b ? b : (a > b ? a : b)); }

/* bounds(q): lb = −inf, ub = +inf, then every box segment intersected in. */
static PyObject *Kernel_bounds(Kernel *k, PyObject *q) {
    if (!ready(k)) return NULL;
    Py_buffer b;
    Py_ssize_t qs, nq;
    const double *qp = q_view(q, &b, &qs, &nq);
    if (!qp) return NULL;
    if (!boxes_fit(k, nq)) { PyBuffer_Release(&b); return NULL; }
    for (int i = 0; i < k->nv; i++) {
        k->lb[i] = -Py_HUGE_VAL;
        k->ub[i] = Py_HUGE_VAL;
    }
    for (int g = 0; g < k->nboxes; g++) {
        const BoxSeg *s = &k->boxes[g];
        for (int i = 0; i < s->n; i++) {
            const double qj = qp[s->iq[i] * qs];
            const int v = s->iv[i];
            k->lb[v] = np_max(k->lb[v], np_min(s->qmin[i] - qj, 0.0));
            k->ub[v] = np_min(k->ub[v], np_max(s->qmax[i] - qj, 0.0));
        }
    }
    for (int g = 0; g < k->nspeeds; g++) {
        const SpeedSeg *s = &k->speeds[g];
        for (int i = 0; i < s->n; i++) {
            const int v = s->iv[i];
            k->lb[v] = np_max(k->lb[v], -s->step[i]);
            k->ub[v] = np_min(k->ub[v], s->step[i]);
        }
    }
    PyBuffer_Release(&b);
    Py_RETURN_NONE;
}

static int rows(Kernel *k, PyObject *q) {
    Py_buffer b;
    Py_ssize_t qs, nq;
    const double *qp = q_view(q, &b, &qs, &nq);
    if (!qp) return -1;
    const int nv = k->nv;
    for (int f = 0; f < k->nframes; f++) {
        const FrameSeg *s = &k->frames[f];
        double *J = s->J.p;
        const Py_ssize_t r = s->J.s0, c = s->J.s1;
        for (int i = 0; i < 6; i++)
            for (int j = 0; j < nv; j++) J[i * r + j * c] = 0.0;
        const double *p = s->trans;
        for (int a = 0; a < s->ncols; a++) {
            const int j = s->cols[a];
            const double *v = k->Jw + 6 * j, *om = v + 3;
            /* linear − p × ω, as pinocchio translates a joint Jacobian to a frame */
            J[0 * r + j * c] = v[0] - (p[1] * om[2] - p[2] * om[1]);
            J[1 * r + j * c] = v[1] - (p[2] * om[0] - p[0] * om[2]);
            J[2 * r + j * c] = v[2] - (p[0] * om[1] - p[1] * om[0]);
            J[3 * r + j * c] = om[0];
            J[4 * r + j * c] = om[1];
            J[5 * r + j * c] = om[2];
        }
        for (int i = 0; i < 3; i++) s->e.p[i * s->e.s0] = s->target[i] - p[i];
    }
    for (int g = 0; g < k->npostures; g++) {
        const PostureSeg *s = &k->postures[g];
        for (int i = 0; i < s->n; i++) {
            if (s->idx[i] >= nq) {
                PyBuffer_Release(&b);
                PyErr_SetString(PyExc_ValueError, "kernel: q is shorter than the robot's configuration");
                return -1;
            }
            s->e.p[i * s->e.s0] = s->ref[i] - qp[s->idx[i] * qs];
        }
    }
    PyBuffer_Release(&b);
    return 0;
}

/* shape(): e ← gain·e, then e[0:n] += feedforward[0:n], for every frame segment (as FrameRows.shape). */
static int shape(Kernel *k) {
    for (int f = 0; f < k->nframes; f++) {
        const FrameSeg *s = &k->frames[f];
        const double g = s->gain[0], nd = s->nff[0];
        if (!(nd == 0.0 || nd == 3.0 || nd == 6.0)) {
            PyErr_SetString(PyExc_ValueError, "kernel: a feedforward has 0, 3 or 6 rows");
            return -1;
        }
        const int n = (int)nd;
        double *e = s->e.p;
        const Py_ssize_t es = s->e.s0;
        if (g != 1.0)
            for (int i = 0; i < 6; i++) e[i * es] *= g;
        for (int i = 0; i < n; i++) e[i * es] += s->ff[i];
    }
    return 0;
}

static void product(Kernel *k) {
    const int m = k->m, n = k->n;
    double *M = k->M;
    int *nz = k->nz;
    memset(M, 0, (size_t)n * n * sizeof(double));
    for (int r = 0; r < m; r++) {
        const double wr = k->w[r];
        const double *je = k->Je + (size_t)r * n;
        double *a = k->WJe + (size_t)r * n;
        int cnt = 0;
        for (int j = 0; j < n; j++) {
            a[j] = je[j] * wr;
            if (a[j] != 0.0) nz[cnt++] = j;   /* a NaN is kept: it must reach M */
        }
        for (int u = 0; u < cnt; u++) {
            const int i = nz[u];
            const double ai = a[i];
            double *Mi = M + (size_t)i * n;
            for (int v = u; v < cnt; v++) Mi[nz[v]] += ai * a[nz[v]];
        }
    }
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++) M[(size_t)j * n + i] = M[(size_t)i * n + j];
}

static PyObject *Kernel_rows(Kernel *k, PyObject *q) {
    if (!ready(k) || rows(k, q) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *Kernel_shape(Kernel *k, PyObject *unused) {
    (void)unused;
    if (!ready(k) || shape(k) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *Kernel_product(Kernel *k, PyObject *unused) {
    (void)unused;
    if (!ready(k)) return NULL;
    product(k);
    Py_RETURN_NONE;
}

static PyObject *Kernel_fill(Kernel *k, PyObject *q) {
    if (!ready(k) || rows(k, q) < 0) return NULL;
    product(k);
    Py_RETURN_NONE;
}

/* solve(q): x = P⁻¹(−c), then the box segments' check of q ⊕ x and the speed segments' of x. Returns
 * dposv's info (> 0: P is not positive definite), −1 when a segment does not admit x, 0 when x is solved
 * and admitted. */
static PyObject *Kernel_solve(Kernel *k, PyObject *q) {
    if (!ready(k)) return NULL;
    Py_buffer b;
    Py_ssize_t qs, nq;
    const double *qp = q_view(q, &b, &qs, &nq);
    if (!qp) return NULL;
    if (!boxes_fit(k, nq)) { PyBuffer_Release(&b); return NULL; }
    int nv = k->nv, n = k->n, one = 1, info = 0;
    char uplo = 'U';
    for (int i = 0; i < nv; i++) {
        memcpy(k->A + (size_t)i * nv, k->M + (size_t)i * n, (size_t)nv * sizeof(double));
        k->x[i] = k->M[(size_t)i * n + nv];
    }
    g_dposv(&uplo, &nv, &one, k->A, &nv, k->x, &nv, &info);
    for (int g = 0; info == 0 && g < k->nboxes; g++) {
        const BoxSeg *s = &k->boxes[g];
        for (int i = 0; i < s->n; i++) {
            double d = (qp[s->iq[i] * qs] + k->x[s->iv[i]]) - s->mid[i];
            d = (d < 0.0 ? -d : d) - s->half[i];
            if (!(d <= 0.0)) { info = -1; break; }   /* a NaN is not admitted either */
        }
    }
    for (int g = 0; info == 0 && g < k->nspeeds; g++) {
        const SpeedSeg *s = &k->speeds[g];
        for (int i = 0; i < s->n; i++) {
            const double d = k->x[s->iv[i]];
            if (!((d < 0.0 ? -d : d) <= s->step[i])) { info = -1; break; }
        }
    }
    PyBuffer_Release(&b);
    return PyLong_FromLong(info);
}

#define AT(v, i) ((v).p[(i) * (v).s0])
#define AT2(v, i, j) ((v).p[(i) * (v).s0 + (j) * (v).s1])

/* The rounds of refine.refine on a box-only QP, from the active set of x0 (see refine.py).
 * Returns 1 (x confirmed: the box-clipped minimiser), 0 (not confirmed), -1 (a reduced P was not
 * positive definite: the caller's numpy form takes over, with its least-squares fallback). */
static int refine_rounds(View P, View c, View lb, View ub, View x0, double tol, View x, double *work, char *lower,
                         char *upper) {
    const int n = (int)c.n0;
    double scale = 0.0;
    for (int i = 0; i < n; i++) {
        double a = AT(c, i) < 0 ? -AT(c, i) : AT(c, i);
        scale = np_max(scale, a);
    }
    scale += 1.0;
    const double ptol = tol * scale;
    const double atol = np_max(1e-7 * scale, 10 * ptol);
    if (!(ptol == ptol)) return 0;                 /* a NaN tolerance confirms nothing */
    for (int i = 0; i < n; i++) {
        const double l = AT(lb, i), u = AT(ub, i), v = AT(x0, i);
        lower[i] = (l - l == 0.0) && (v <= l + atol);   /* l − l == 0: l is finite */
        upper[i] = (u - u == 0.0) && (v >= u - atol) && !lower[i];
    }
    double *Pf = work, *rhs = work + (size_t)n * n, *g = rhs + n, *xx = g + n;
    int *fr = (int *)(xx + n);
    for (int round = 0; round < 12; round++) {
        int nf = 0;
        for (int i = 0; i < n; i++) {
            xx[i] = lower[i] ? AT(lb, i) : (upper[i] ? AT(ub, i) : 0.0);
            if (!lower[i] && !upper[i]) fr[nf++] = i;
        }
        if (nf) {
            for (int a = 0; a < nf; a++) {
                const int i = fr[a];
                double r = -AT(c, i), s = 0.0;
                for (int j = 0; j < n; j++)
                    if (lower[j] || upper[j]) s += AT2(P, i, j) * xx[j];
                rhs[a] = r - s;
                for (int b = 0; b < nf; b++) Pf[(size_t)a * nf + b] = AT2(P, i, fr[b]);
            }
            int one = 1, info = 0, nn = nf;
            char uplo = 'U';
            g_dposv(&uplo, &nn, &one, Pf, &nn, rhs, &nn, &info);
            if (info != 0) return -1;
            for (int a = 0; a < nf; a++) xx[fr[a]] = rhs[a];
        }
        for (int i = 0; i < n; i++)
            if (!(xx[i] - xx[i] == 0.0)) return 0;    /* not finite */
        for (int i = 0; i < n; i++) {
            double s = 0.0;
            for (int j = 0; j < n; j++) s += AT2(P, i, j) * xx[j];
            g[i] = s + AT(c, i);
        }
        /* the worst violated bound of a free variable, the worst wrong-sign multiplier of a fixed one */
        double wp = -Py_HUGE_VAL, wd = -Py_HUGE_VAL;
        int wp_i = -1, wp_up = 0, wd_i = -1, wd_up = 0;
        for (int pass = 0; pass < 2; pass++) {       /* lower bounds first, then upper ones, as refine.py */
            for (int i = 0; i < n; i++) {
                const int fixed = lower[i] || upper[i];
                if (!fixed) {
                    const double v = pass == 0 ? AT(lb, i) - xx[i] : xx[i] - AT(ub, i);
                    if (v != v) return 0;          /* a NaN bound: not confirmed (numpy's max would be NaN) */
                    if (v > wp) { wp = v; wp_i = i; wp_up = pass; }
                } else if (pass == 0 ? lower[i] : upper[i]) {
                    const double d = pass == 0 ? -g[i] : g[i];
                    if (d != d) return 0;
                    if (d > wd) { wd = d; wd_i = i; wd_up = pass; }
                }
            }
        }
        if (wp <= ptol && wd <= ptol) {
            for (int i = 0; i < n; i++) AT(x, i) = np_min(np_max(xx[i], AT(lb, i)), AT(ub, i));
            return 1;
        }
        if (wp > ptol && wp_i >= 0) {
            if (wp_up) upper[wp_i] = 1; else lower[wp_i] = 1;
        } else if (wd_i >= 0) {
            if (wd_up) upper[wd_i] = 0; else lower[wd_i] = 0;
        } else {
            return 0;
        }
    }
    return 0;
}

/* refine_box(P, c, lb, ub, x0, tol, x) -> 1 / 0 / -1 (see refine_rounds) */
static PyObject *refine_box(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[7];
    double tol;
    if (!PyArg_ParseTuple(args, "OOOOOdO", &o[0], &o[1], &o[2], &o[3], &o[4], &tol, &o[6])) return NULL;
    static const char *names[7] = {"P", "c", "lb", "ub", "x0", "", "x"};
    Py_buffer b[7];
    View v[7];
    int got = 0, result = -2;
    for (int i = 0; i < 7; i++) {
        if (i == 5) continue;
        if (view_of(o[i], &b[i], i == 0 ? 2 : 1, i == 6, &v[i], names[i]) < 0) goto done;
        got |= 1 << i;
    }
    const Py_ssize_t n = v[1].n0;
    if (v[0].n0 != n || v[0].n1 != n || v[2].n0 != n || v[3].n0 != n || v[4].n0 != n || v[6].n0 != n) {
        PyErr_SetString(PyExc_ValueError, "refine_box: P, c, lb, ub, x0 and x must agree in size");
        goto done;
    }
    double *work = PyMem_Malloc(((size_t)n * n + 4 * (size_t)n + 1) * sizeof(double));
    char *flags = PyMem_Malloc(2 * (size_t)n + 1);
    if (!work || !flags) {
        PyMem_Free(work);
        PyMem_Free(flags);
        PyErr_NoMemory();
        goto done;
    }
    result = refine_rounds(v[0], v[1], v[2], v[3], v[4], tol, v[6], work, flags, flags + n);
    PyMem_Free(work);
    PyMem_Free(flags);
done:
    for (int i = 0; i < 7; i++)
        if (got & (1 << i)) PyBuffer_Release(&b[i]);
    if (result == -2) return NULL;
    return PyLong_FromLong(result);
}

static PyMethodDef module_methods[] = {
    {"refine_box", refine_box, METH_VARARGS, "refine_box(P, c, lb, ub, x0, tol, x) -> 1 confirmed, 0 not, -1 "
     "a reduced P not positive definite"},
    {NULL, NULL, 0, NULL},
};

static PyMethodDef Kernel_methods[] = {
    {"rows", (PyCFunction)Kernel_rows, METH_O, "rows(q): the frame and posture segments' rows at q."},
    {"shape", (PyCFunction)Kernel_shape, METH_NOARGS, "shape(): the frame segments' gains and feedforward applied."},
    {"product", (PyCFunction)Kernel_product, METH_NOARGS, "product(): WJe = Je ∘ w and M = WJeᵀ WJe."},
    {"fill", (PyCFunction)Kernel_fill, METH_O, "fill(q): rows(q), then product()."},
    {"bounds", (PyCFunction)Kernel_bounds, METH_O, "bounds(q): lb, ub from the box and speed segments at q."},
    {"solve", (PyCFunction)Kernel_solve, METH_O,
     "solve(q) -> 0 (admitted), -1 (a box or speed segment refuses) or dposv's info."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "wbik.core.kernel._step.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The compiled rows, product and solve of one QP builder's buffers (see the module).",
    .tp_methods = Kernel_methods,
    .tp_init = (initproc)Kernel_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_step", "The compiled part of one IK step (see step.c).", -1, module_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__step(void) {
    if (find_dposv() < 0) return NULL;
    if (PyType_Ready(&KernelType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
