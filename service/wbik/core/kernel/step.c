/* The compiled part of one IK step: the rows of frame and posture tasks with their shaping and
 * weights, the Gram matrix of the weighted rows (its leading block is the QP's P, its last column −c)
 * and the Cholesky solve of the unconstrained
 * minimiser, in one call each.
 *
 * It does what the numpy path of wbik.core.builder does, on the same buffers (every array is handed
 * over once, when the kernel is made, and held for its lifetime; the tasks' own arrays are read at
 * every call, so what a user writes into a task is in the next fill). It knows nothing of tasks or
 * robots: the Python side (wbik/core/kernel/__init__.py) lays the segments out.
 *
 *   frame segment:   J (6 × nv) = the frame's LOCAL_WORLD_ALIGNED Jacobian from pinocchio's world
 *                    joint Jacobians data.J over the columns that support the frame's joint,
 *                    e[0:3] = target − p (the frame origin p from data.oMf);
 *   posture segment: e = ref − q[idx];
 *   both, then:      e ← gain·e, e[0:n] += feedforward[0:n] (n the task's feedforward rows, 0 for
 *                    none), and the rows' weights w = weight·on (on: 1, or 0 for a task switched
 *                    off; rows past the task's weights weigh 0);
 *   product:         weighted = w ∘ stacked (row by row; stacked = [J | e*], the builder's rows),
 *                    gram = weightedᵀ weighted, summed row by row over the non-zero
 *                    entries of each weighted row (the rows of a frame task touch a leg's columns
 *                    and the base's, the damping rows one column);
 *   box segment:     a joint position limit's box on the step, lb_v = max(lb_v, min(q_min − q_j, 0)),
 *                    ub_v = min(ub_v, max(q_max − q_j, 0)), and whether q_j + Δq_j stays within
 *                    [q_min, q_max] (|q_j + Δq_j − mid| − half ≤ 0);
 *   speed segment:   a joint velocity limit's box, lb_v = max(lb_v, −s_j), ub_v = min(ub_v, s_j) with
 *                    s_j = v_max·dt, and whether |Δq_j| ≤ s_j;
 *   solve:           x = P⁻¹ (−c) by LAPACK's dposv, P and −c being gram's leading nv × nv block and its
 *                    last column, then the box and speed segments' check of x.
 *
 * A function besides: refine_box, the exact refinement of an iterative backend's answer to a QP whose
 * only constraints are a box (wbik/core/backends/refine.py has the method and its numpy form for every
 * QP). LAPACK's dposv is scipy's: the Python side hands its capsule to set_dposv once, at import.
 *
 * Built with -ffp-contract=off: no fused multiply-add, so the frame rows are the same to the bit as
 * pinocchio's getFrameJacobian.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <string.h>

typedef void (*dposv_t)(char *, int *, int *, double *, int *, double *, int *, int *);

static dposv_t g_dposv;
static PyObject *g_dposv_owner;   /* the capsule: keeps scipy's LAPACK loaded */

typedef struct {          /* a strided view of doubles (strides in elements) */
    double *p;
    Py_ssize_t n0, n1, s0, s1;
} View;

typedef struct {          /* a task's rows: views into the builder's e and w, the task's own arrays */
    View e, w;
    const double *weight, *on, *gain, *ff, *nff;
    int nweight, nffmax;
} Rows;

typedef struct {
    const double *trans, *target;
    int *cols;
    int ncols;
    View J;
    Rows r;
} FrameSeg;

typedef struct {
    int *idx;
    int n;
    const double *ref;
    Rows r;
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
    int nv, nq;           /* q holds at least nq entries */
    FrameSeg *frames;
    int nframes;
    PostureSeg *postures;
    int npostures;
    BoxSeg *boxes;
    int nboxes;
    SpeedSeg *speeds;
    int nspeeds;
    double *lb, *ub;      /* the builder's box (nv each) */
    double *stacked, *w, *weighted, *gram, *x;
    int m, n;             /* stacked, weighted: m × n (C order, n = nv + 1); gram: n × n */
    double *A;            /* dposv's scratch: nv × nv */
    int *nz;              /* the non-zero columns of one weighted row */
    int ready;            /* set by a successful __init__ only */
} Kernel;

static void kernel_free(Kernel *k) {
    for (int i = 0; i < k->nbufs; i++) PyBuffer_Release(&k->bufs[i]);
    PyMem_Free(k->bufs);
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
    PyMem_Free(k->A);
    PyMem_Free(k->nz);
    Py_ssize_t keep = offsetof(Kernel, bufs);   /* everything after the object header back to zero */
    memset((char *)k + keep, 0, sizeof(Kernel) - (size_t)keep);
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

/* take, then check a 1-D view of n elements (any n when n < 0) or a strided one (strided != 0). */
static int take_vector(Kernel *k, PyObject *obj, Py_ssize_t n, int writable, int strided, View *v, const char *what) {
    if (take(k, obj, 1, writable, v, what) < 0) return -1;
    if ((n >= 0 && v->n0 != n) || (!strided && v->s0 != 1)) {
        PyErr_Format(PyExc_ValueError, "kernel: %s must have %zd contiguous entries", what, n);
        return -1;
    }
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

/* A task's rows from (e, w, weight, on, gain, feedforward, feedforward rows), n rows. */
static int take_rows(Kernel *k, PyObject *const *o, Py_ssize_t n, Rows *r) {
    View vw, vo, vg, vf, vn;
    if (take_vector(k, o[0], n, 1, 1, &r->e, "e rows") < 0 || take_vector(k, o[1], n, 1, 1, &r->w, "w rows") < 0 ||
        take_vector(k, o[2], -1, 0, 0, &vw, "weight") < 0 || take_vector(k, o[3], 1, 0, 1, &vo, "enabled") < 0 ||
        take_vector(k, o[4], 1, 0, 1, &vg, "gain") < 0 || take_vector(k, o[5], -1, 0, 0, &vf, "feedforward") < 0 ||
        take_vector(k, o[6], 1, 0, 1, &vn, "feedforward rows") < 0)
        return -1;
    if (vw.n0 > n || vf.n0 > n) {
        PyErr_SetString(PyExc_ValueError, "kernel: a task's weights or feedforward outnumber its rows");
        return -1;
    }
    r->weight = vw.p;
    r->nweight = (int)vw.n0;
    r->on = vo.p;
    r->gain = vg.p;
    r->ff = vf.p;
    r->nffmax = (int)vf.n0;
    r->nff = vn.p;
    return 0;
}

/* Segments of one kind from a sequence of tuples: parse(k, items of one tuple, index) for each. */
typedef int (*parse_t)(Kernel *k, PyObject *const *items, Py_ssize_t i);

static int take_segments(Kernel *k, PyObject *seq, Py_ssize_t arity, size_t size, void **out, int *count,
                         parse_t parse, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(fast);
    *out = PyMem_Calloc((size_t)(n ? n : 1), size);
    if (!*out) { Py_DECREF(fast); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(fast, i);
        if (!PyTuple_Check(item) || PyTuple_GET_SIZE(item) != arity) {
            PyErr_Format(PyExc_TypeError, "kernel: %s: each segment is a tuple of %zd", what, arity);
            Py_DECREF(fast);
            return -1;
        }
        *count = (int)i + 1;  /* freed by kernel_free from here on, whole or not */
        if (parse(k, &PyTuple_GET_ITEM(item, 0), i) < 0) { Py_DECREF(fast); return -1; }
    }
    Py_DECREF(fast);
    return 0;
}

/* (translation (3,), target (3,), support columns, J (6, nv), e (6,), w (6,), weight, enabled, gain,
 *  feedforward, feedforward rows) */
static int parse_frame(Kernel *k, PyObject *const *o, Py_ssize_t i) {
    FrameSeg *s = &k->frames[i];
    View vt, vg;
    if (take_vector(k, o[0], 3, 0, 0, &vt, "translation") < 0 || take_vector(k, o[1], 3, 0, 0, &vg, "target") < 0 ||
        take(k, o[3], 2, 1, &s->J, "frame J") < 0 || take_rows(k, o + 4, 6, &s->r) < 0)
        return -1;
    if (s->J.n0 != 6 || s->J.n1 != k->nv) {
        PyErr_SetString(PyExc_ValueError, "kernel: a frame segment's J must be 6 × nv");
        return -1;
    }
    s->trans = vt.p;
    s->target = vg.p;
    s->cols = int_list(o[2], &s->ncols, k->nv, "support column");
    return s->cols ? 0 : -1;
}

/* (q indices, ref (n,), e (n,), w (n,), weight, enabled, gain, feedforward, feedforward rows) */
static int parse_posture(Kernel *k, PyObject *const *o, Py_ssize_t i) {
    PostureSeg *s = &k->postures[i];
    View vr;
    s->idx = int_list(o[0], &s->n, k->nq, "posture q");
    if (!s->idx || take_vector(k, o[1], s->n, 0, 0, &vr, "posture ref") < 0 || take_rows(k, o + 2, s->n, &s->r) < 0)
        return -1;
    s->ref = vr.p;
    return 0;
}

/* (q indices, v indices, q_min, q_max, mid, half) */
static int parse_box(Kernel *k, PyObject *const *o, Py_ssize_t i) {
    BoxSeg *s = &k->boxes[i];
    int n2 = 0;
    View v[4];
    s->iq = int_list(o[0], &s->n, k->nq, "box q");
    s->iv = s->iq ? int_list(o[1], &n2, k->nv, "box v") : NULL;
    if (!s->iv) return -1;
    if (n2 != s->n) {
        PyErr_SetString(PyExc_ValueError, "kernel: a box segment's q and v indices differ in number");
        return -1;
    }
    for (int j = 0; j < 4; j++)
        if (take_vector(k, o[2 + j], s->n, 0, 0, &v[j], "box bound") < 0) return -1;
    s->qmin = v[0].p;
    s->qmax = v[1].p;
    s->mid = v[2].p;
    s->half = v[3].p;
    return 0;
}

/* (v indices, v_max·dt per joint) */
static int parse_speed(Kernel *k, PyObject *const *o, Py_ssize_t i) {
    SpeedSeg *s = &k->speeds[i];
    View v;
    s->iv = int_list(o[0], &s->n, k->nv, "speed v");
    if (!s->iv || take_vector(k, o[1], s->n, 0, 0, &v, "speed step") < 0) return -1;
    s->step = v.p;
    return 0;
}

/* Kernel(Jw, frames, postures, boxes, speeds, stacked, w, weighted, gram, x, lb, ub, nq) */
static int Kernel_init(Kernel *k, PyObject *args, PyObject *kw) {
    PyObject *Jw, *frames, *postures, *boxes, *speeds, *stacked, *w, *weighted, *gram, *x, *lb, *ub;
    int nq;
    (void)kw;
    kernel_free(k);
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOi", &Jw, &frames, &postures, &boxes, &speeds, &stacked, &w, &weighted, &gram, &x,
                          &lb,
                          &ub, &nq))
        return -1;
    View vj, vje;
    if (take(k, Jw, 2, 0, &vj, "Jw") < 0) return -1;
    if (vj.n0 != 6 || vj.s0 != 1 || vj.s1 != 6) {
        PyErr_SetString(PyExc_ValueError, "kernel: Jw must be pinocchio's data.J (6 × nv, column-major)");
        return -1;
    }
    k->Jw = vj.p;
    int nv = k->nv = (int)vj.n1;
    k->nq = nq;
    if (take(k, stacked, 2, 1, &vje, "stacked") < 0) return -1;
    k->m = (int)vje.n0;
    k->n = (int)vje.n1;
    if (k->n != nv + 1) {
        PyErr_SetString(PyExc_ValueError, "kernel: stacked must have nv + 1 columns");
        return -1;
    }
    if (take_contiguous(k, stacked, 2, k->m, k->n, &k->stacked, "stacked") < 0 ||
        take_contiguous(k, w, 1, k->m, 1, &k->w, "w") < 0 ||
        take_contiguous(k, weighted, 2, k->m, k->n, &k->weighted, "weighted") < 0 ||
        take_contiguous(k, gram, 2, k->n, k->n, &k->gram, "gram") < 0 || take_contiguous(k, x, 1, nv, 1, &k->x, "x") < 0 ||
        take_contiguous(k, lb, 1, nv, 1, &k->lb, "lb") < 0 || take_contiguous(k, ub, 1, nv, 1, &k->ub, "ub") < 0)
        return -1;
    k->A = PyMem_Malloc((size_t)nv * nv * sizeof(double));
    k->nz = PyMem_Malloc((size_t)k->n * sizeof(int));
    if (!k->A || !k->nz) { PyErr_NoMemory(); return -1; }
    if (take_segments(k, frames, 11, sizeof(FrameSeg), (void **)&k->frames, &k->nframes, parse_frame, "frames") < 0 ||
        take_segments(k, postures, 9, sizeof(PostureSeg), (void **)&k->postures, &k->npostures, parse_posture,
                      "postures") < 0 ||
        take_segments(k, boxes, 6, sizeof(BoxSeg), (void **)&k->boxes, &k->nboxes, parse_box, "boxes") < 0 ||
        take_segments(k, speeds, 2, sizeof(SpeedSeg), (void **)&k->speeds, &k->nspeeds, parse_speed, "speeds") < 0)
        return -1;
    k->ready = 1;
    return 0;
}

static int ready(const Kernel *k) {
    if (k->ready) return 1;
    PyErr_SetString(PyExc_RuntimeError, "kernel: not initialised (its __init__ failed or never ran)");
    return 0;
}

static int lapack_ready(void) {
    if (g_dposv) return 1;
    PyErr_SetString(PyExc_RuntimeError, "kernel: LAPACK's dposv was not given (set_dposv)");
    return 0;
}

/* q's elements and stride, or NULL with an error set (the buffer is released by the caller). */
static const double *q_view(const Kernel *k, PyObject *q, Py_buffer *b, Py_ssize_t *qs) {
    View v;
    if (view_of(q, b, 1, 0, &v, "q") < 0) return NULL;
    if (v.n0 < k->nq) {
        PyBuffer_Release(b);
        PyErr_SetString(PyExc_ValueError, "kernel: q is shorter than the robot's configuration");
        return NULL;
    }
    *qs = v.s0;
    return v.p;
}

/* numpy's minimum and maximum: a NaN on either side is the result */
static double np_min(double a, double b) { return a != a ? a : (b != b ? b : (a < b ? a : b)); }
static double np_max(double a, double b) { return a != a ? a : (b != b ? b : (a > b ? a : b)); }

/* bounds(q): lb = −inf, ub = +inf, then every box and speed segment intersected in. */
static PyObject *Kernel_bounds(Kernel *k, PyObject *q) {
    if (!ready(k)) return NULL;
    Py_buffer b;
    Py_ssize_t qs;
    const double *qp = q_view(k, q, &b, &qs);
    if (!qp) return NULL;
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

/* e ← gain·e, e[0:n] += feedforward[0:n]; w = weight·on (0 past the task's weights): as the numpy
 * fillers' shape and fill_weights. */
static int shape_and_weigh(const Rows *r, int rows) {
    const double g = r->gain[0], nd = r->nff[0], on = r->on[0];
    if (!(nd >= 0.0 && nd <= r->nffmax && nd == (double)(int)nd)) {
        PyErr_Format(PyExc_ValueError, "kernel: a feedforward has 0 to %d rows", r->nffmax);
        return -1;
    }
    const int n = (int)nd;
    double *e = r->e.p, *w = r->w.p;
    const Py_ssize_t es = r->e.s0, ws = r->w.s0;
    if (g != 1.0)
        for (int i = 0; i < rows; i++) e[i * es] *= g;
    for (int i = 0; i < n; i++) e[i * es] += r->ff[i];
    for (int i = 0; i < rows; i++) w[i * ws] = i < r->nweight ? r->weight[i] * on : 0.0;
    return 0;
}

static int rows(Kernel *k, const double *qp, Py_ssize_t qs) {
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
        for (int i = 0; i < 3; i++) s->r.e.p[i * s->r.e.s0] = s->target[i] - p[i];
        if (shape_and_weigh(&s->r, 6) < 0) return -1;
    }
    for (int g = 0; g < k->npostures; g++) {
        const PostureSeg *s = &k->postures[g];
        for (int i = 0; i < s->n; i++) s->r.e.p[i * s->r.e.s0] = s->ref[i] - qp[s->idx[i] * qs];
        if (shape_and_weigh(&s->r, s->n) < 0) return -1;
    }
    return 0;
}

static void product(Kernel *k) {
    const int m = k->m, n = k->n;
    double *M = k->gram;
    int *nz = k->nz;
    memset(M, 0, (size_t)n * n * sizeof(double));
    for (int r = 0; r < m; r++) {
        const double wr = k->w[r];
        const double *je = k->stacked + (size_t)r * n;
        double *a = k->weighted + (size_t)r * n;
        int cnt = 0;
        for (int j = 0; j < n; j++) {
            a[j] = je[j] * wr;
            if (a[j] != 0.0) nz[cnt++] = j;   /* a NaN is kept: it must reach gram */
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

/* fill(q): every segment's rows, shaping and weights, then weighted and gram. */
static PyObject *Kernel_fill(Kernel *k, PyObject *q) {
    if (!ready(k)) return NULL;
    Py_buffer b;
    Py_ssize_t qs;
    const double *qp = q_view(k, q, &b, &qs);
    if (!qp) return NULL;
    const int ok = rows(k, qp, qs);
    PyBuffer_Release(&b);
    if (ok < 0) return NULL;
    product(k);
    Py_RETURN_NONE;
}

/* solve(q): x = P⁻¹(−c), then the box segments' check of q ⊕ x and the speed segments' of x. Returns
 * dposv's info (> 0: P is not positive definite), −1 when a segment does not admit x, 0 when x is solved
 * and admitted. */
static PyObject *Kernel_solve(Kernel *k, PyObject *q) {
    if (!ready(k) || !lapack_ready()) return NULL;
    Py_buffer b;
    Py_ssize_t qs;
    const double *qp = q_view(k, q, &b, &qs);
    if (!qp) return NULL;
    int nv = k->nv, n = k->n, one = 1, info = 0;
    char uplo = 'U';
    for (int i = 0; i < nv; i++) {
        memcpy(k->A + (size_t)i * nv, k->gram + (size_t)i * n, (size_t)nv * sizeof(double));
        k->x[i] = k->gram[(size_t)i * n + nv];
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
    if (!lapack_ready() || !PyArg_ParseTuple(args, "OOOOOdO", &o[0], &o[1], &o[2], &o[3], &o[4], &tol, &o[6]))
        return NULL;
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

/* set_dposv(capsule): LAPACK's dposv from a capsule whose signature the caller checked (scipy's
 * cython_lapack exports one). */
static PyObject *set_dposv(PyObject *self, PyObject *capsule) {
    (void)self;
    if (!PyCapsule_CheckExact(capsule)) {
        PyErr_SetString(PyExc_TypeError, "set_dposv: a capsule is needed");
        return NULL;
    }
    void *p = PyCapsule_GetPointer(capsule, PyCapsule_GetName(capsule));
    if (!p) return NULL;
    Py_INCREF(capsule);
    PyObject *old = g_dposv_owner;
    g_dposv_owner = capsule;
    Py_XDECREF(old);
    g_dposv = (dposv_t)p;
    Py_RETURN_NONE;
}

static PyMethodDef module_methods[] = {
    {"refine_box", refine_box, METH_VARARGS, "refine_box(P, c, lb, ub, x0, tol, x) -> 1 confirmed, 0 not, -1 "
     "a reduced P not positive definite"},
    {"set_dposv", set_dposv, METH_O, "set_dposv(capsule): the LAPACK dposv the kernel calls."},
    {NULL, NULL, 0, NULL},
};

static PyMethodDef Kernel_methods[] = {
    {"fill", (PyCFunction)Kernel_fill, METH_O, "fill(q): the segments' rows, shaping and weights at q, then weighted and gram."},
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
