/*
 * Copyright 2026 dynarray_ros developers
 * Licensed under the Apache License, Version 2.0
 *
 * The compiled loops of evidence_grid.py: the inverse sensor model's two affine maps and the log-odds sum.
 *
 *   sensor_map(f, b, lo, hi, bottom, top, take_max, out)
 *       d = float32(f[i]) - b;  out[i] = clip(max(d * lo, d * hi) if take_max else min(...), bottom, top)
 *       f: float32 or float64 (n,); out: writable float32 (n,); the scalars are float32 values.
 *   add_doubled(log_odds, x)
 *       log_odds[i] += float64(x[i] * 2)      log_odds: writable float64 (n,); x: float32 (n,)
 *
 * Each is one pass where numpy takes five and two, with the same float32 operations in the same order
 * (a subtraction, two products, a maximum or minimum, a clip; a doubling, then the float64 sum), so the
 * results have numpy's bits.  The inputs are finite (the evidence grid refuses a measurement holding NaN or
 * Inf before it maps it).  The arctanh between the two stays numpy's.  The GIL is released for the loops.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "buffer_checks.h"

static inline float mapped(float d, float lo, float hi, float bottom, float top, int take_max)
{
    float a = d * lo, c = d * hi;
    float x = take_max ? (c > a ? c : a) : (c < a ? c : a);
    x = x < bottom ? bottom : x;
    return x > top ? top : x;
}

static PyObject *sensor_map(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *f_obj, *out_obj;
    float b, lo, hi, bottom, top;
    int take_max;
    if (!PyArg_ParseTuple(args, "OfffffpO", &f_obj, &b, &lo, &hi, &bottom, &top, &take_max, &out_obj)) {
        return NULL;
    }
    Py_buffer f, out;
    if (take_buffer(f_obj, &f, 0, "fd", "f", "float32 or float64") < 0) {
        return NULL;
    }
    if (take_buffer(out_obj, &out, 1, "f", "out", "float32") < 0) {
        PyBuffer_Release(&f);
        return NULL;
    }
    PyObject *result = NULL;
    Py_ssize_t n = f.len / f.itemsize;
    if (out.len / 4 != n) {
        PyErr_Format(PyExc_ValueError, "out has %zd entries for %zd values", out.len / 4, n);
    } else {
        float *o = (float *)out.buf;
        int wide = f.itemsize == 8;
        Py_BEGIN_ALLOW_THREADS
        if (wide) {
            const double *v = (const double *)f.buf;
            for (Py_ssize_t i = 0; i < n; i++) {
                o[i] = mapped((float)v[i] - b, lo, hi, bottom, top, take_max);
            }
        } else {
            const float *v = (const float *)f.buf;
            for (Py_ssize_t i = 0; i < n; i++) {
                o[i] = mapped(v[i] - b, lo, hi, bottom, top, take_max);
            }
        }
        Py_END_ALLOW_THREADS
        result = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&out);
    PyBuffer_Release(&f);
    return result;
}

static PyObject *add_doubled(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *acc_obj, *x_obj;
    if (!PyArg_ParseTuple(args, "OO", &acc_obj, &x_obj)) {
        return NULL;
    }
    Py_buffer acc, x;
    if (take_buffer(acc_obj, &acc, 1, "d", "log_odds", "float64") < 0) {
        return NULL;
    }
    if (take_buffer(x_obj, &x, 0, "f", "x", "float32") < 0) {
        PyBuffer_Release(&acc);
        return NULL;
    }
    PyObject *result = NULL;
    Py_ssize_t n = acc.len / 8;
    if (x.len / 4 != n) {
        PyErr_Format(PyExc_ValueError, "x has %zd entries for %zd log-odds", x.len / 4, n);
    } else {
        double *a = (double *)acc.buf;
        const float *v = (const float *)x.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++) {
            a[i] += (double)(v[i] * 2.0f);
        }
        Py_END_ALLOW_THREADS
        result = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&x);
    PyBuffer_Release(&acc);
    return result;
}

static PyMethodDef methods[] = {
    {"sensor_map", sensor_map, METH_VARARGS,
     "sensor_map(f, b, lo, hi, bottom, top, take_max, out): the sensor model's clipped affine maps."},
    {"add_doubled", add_doubled, METH_VARARGS, "add_doubled(log_odds, x): log_odds += 2 x."},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "evidence_loops",
    "Compiled loops of dynarray_ros.acoustics.evidence_grid (see the C file's header).", -1, methods,
    NULL, NULL, NULL, NULL
};

PyMODINIT_FUNC PyInit_evidence_loops(void)
{
    return PyModule_Create(&module);
}
