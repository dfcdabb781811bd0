/* LAPACK's dposv as scipy links it, for the compiled kernels (step.c, kalman.c).
 *
 * scipy.linalg.cython_lapack exports its LAPACK routines as capsules; the capsule's name is the C
 * signature, which is checked before the pointer is used. The module that includes this file calls
 * find_dposv() once, when it is imported, and keeps scipy's LAPACK loaded from then on.
 */
#ifndef WBIK_KERNEL_LAPACK_H
#define WBIK_KERNEL_LAPACK_H

#include <Python.h>
#include <string.h>

typedef void (*dposv_t)(char *, int *, int *, double *, int *, double *, int *, int *);

static dposv_t g_dposv;

static int find_dposv(void) {
    PyObject *mod = PyImport_ImportModule("scipy.linalg.cython_lapack");
    if (!mod) return -1;
    PyObject *capi = PyObject_GetAttrString(mod, "__pyx_capi__");
    Py_DECREF(mod);
    if (!capi) return -1;
    PyObject *cap = PyMapping_GetItemString(capi, "dposv");
    Py_DECREF(capi);
    if (!cap) return -1;
    const char *name = PyCapsule_GetName(cap);
    static const char *want = "void (char *, int *, int *, __pyx_t_5scipy_6linalg_13cython_lapack_d *, int *, "
                              "__pyx_t_5scipy_6linalg_13cython_lapack_d *, int *, int *)";
    if (!name || strcmp(name, want) != 0) {
        Py_DECREF(cap);
        PyErr_Format(PyExc_ImportError, "kernel: scipy's dposv has an unexpected signature (%s)", name ? name : "?");
        return -1;
    }
    g_dposv = (dposv_t)PyCapsule_GetPointer(cap, name);
    Py_DECREF(cap);
    return g_dposv ? 0 : -1;
}

#endif
