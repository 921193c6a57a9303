/*
 * Copyright 2026 dynarray_ros developers
 * Licensed under the Apache License, Version 2.0
 *
 * The compiled loops of likelihood_gather.py: each cell's sum of its pairs' table entries.
 *
 *   sum_lookups(tables, indices, out, start, stop)
 *       out[i] = 0 + tables[0][indices[0][i]] + tables[1][indices[1][i]] + ...   for start <= i < stop
 *       tables: float32 arrays; indices: uint16 or uint32 arrays (one per table, each >= stop long);
 *       out: a writable float32 array >= stop long.
 *   sum_rows(x, cols, out)
 *       out[i] = 0 + x[cols[i, 0]] + x[cols[i, 1]] + ...                       for every row i
 *       x: float32; cols: int32 (m, k) C-contiguous; out: writable float32 (m,).
 *
 * Every sum adds float32 values in pair order, starting from 0, so the result has the bits of a numpy
 * take-and-add per pair (0 + a == a except for the sign of a zero).  The loops do not check the entries of
 * the index arrays: the Python caller checks each array's largest entry against its table once, when it
 * first sees the array (likelihood_gather.py), and a check inside the loop costs half its speed (it stops
 * the compiler from vectorising).  The lengths of every buffer are checked here on each call.  The GIL is
 * released for the loops, so row blocks can be summed on several threads at once.
 *
 * Cells go in blocks of BLOCK: the block's partial sums stay in L1 while each pair's index array is read
 * once, in order; pairs are added two at a time where both use uint16 indices (fewer passes over the
 * partial sums).
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#include "buffer_checks.h"

/* cells per block: 4 KiB of partial sums, well inside L1 beside the streamed indices */
#define BLOCK 1024
/* more pairs than this is refused (a grid has at most a few hundred) */
#define MAX_TABLES 4096

typedef struct {
    const float *table;
    Py_ssize_t size;
    const void *index;
    int wide;            /* 0: uint16 indices, 1: uint32 */
} Lookup;

static void add_pair(float *acc, Py_ssize_t m, Py_ssize_t a, const Lookup *l)
{
    const float *t = l->table;
    if (l->wide) {
        const uint32_t *ix = (const uint32_t *)l->index + a;
        for (Py_ssize_t i = 0; i < m; i++) {
            acc[i] += t[ix[i]];
        }
    } else {
        const uint16_t *ix = (const uint16_t *)l->index + a;
        for (Py_ssize_t i = 0; i < m; i++) {
            acc[i] += t[ix[i]];
        }
    }
}

/* acc[i] = (acc[i] + t0[i0[i]]) + t1[i1[i]]: the same additions, in the same order, as two add_pair */
static void add_two_narrow(float *acc, Py_ssize_t m, Py_ssize_t a, const Lookup *l0, const Lookup *l1)
{
    const float *t0 = l0->table, *t1 = l1->table;
    const uint16_t *i0 = (const uint16_t *)l0->index + a, *i1 = (const uint16_t *)l1->index + a;
    for (Py_ssize_t i = 0; i < m; i++) {
        acc[i] = (acc[i] + t0[i0[i]]) + t1[i1[i]];
    }
}

static void sum_blocks(const Lookup *lookups, Py_ssize_t n, float *out, Py_ssize_t start, Py_ssize_t stop)
{
    float acc[BLOCK];
    for (Py_ssize_t a = start; a < stop; a += BLOCK) {
        Py_ssize_t m = stop - a < BLOCK ? stop - a : BLOCK;
        memset(acc, 0, sizeof(float) * (size_t)m);
        Py_ssize_t p = 0;
        while (p < n) {
            if (p + 1 < n && !lookups[p].wide && !lookups[p + 1].wide) {
                add_two_narrow(acc, m, a, &lookups[p], &lookups[p + 1]);
                p += 2;
            } else {
                add_pair(acc, m, a, &lookups[p]);
                p += 1;
            }
        }
        memcpy(out + a, acc, sizeof(float) * (size_t)m);
    }
}

static void release_all(Py_buffer *views, Py_ssize_t n)
{
    for (Py_ssize_t k = 0; k < n; k++) {
        PyBuffer_Release(&views[k]);
    }
}

/* Fill lookups[p] from tables[p] and indices[p]; views holds 2 n buffers. Returns the buffers taken. */
static Py_ssize_t take_lookups(PyObject *tables, PyObject *indices, Py_ssize_t n, Py_ssize_t stop,
                               Lookup *lookups, Py_buffer *views)
{
    Py_ssize_t taken = 0;
    for (Py_ssize_t p = 0; p < n; p++) {
        PyObject *t = PySequence_Fast_GET_ITEM(tables, p);
        PyObject *ix = PySequence_Fast_GET_ITEM(indices, p);
        if (take_buffer(t, &views[taken], 0, "f", "every table", "float32") < 0) {
            return -1 - taken;
        }
        taken++;
        if (take_buffer(ix, &views[taken], 0, "HI", "every index array", "uint16 or uint32") < 0) {
            return -1 - taken;
        }
        taken++;
        Py_buffer *iv = &views[taken - 1];
        if (iv->len / iv->itemsize < stop) {
            PyErr_Format(PyExc_ValueError, "index array %zd has %zd entries, fewer than stop (%zd)",
                         p, iv->len / iv->itemsize, stop);
            return -1 - taken;
        }
        lookups[p].table = (const float *)views[taken - 2].buf;
        lookups[p].size = views[taken - 2].len / 4;
        lookups[p].index = iv->buf;
        lookups[p].wide = iv->itemsize == 4;
    }
    return taken;
}

static PyObject *sum_lookups(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *tables_obj, *indices_obj, *out_obj;
    Py_ssize_t start, stop;
    if (!PyArg_ParseTuple(args, "OOOnn", &tables_obj, &indices_obj, &out_obj, &start, &stop)) {
        return NULL;
    }
    PyObject *tables = PySequence_Fast(tables_obj, "tables must be a sequence of arrays");
    if (tables == NULL) {
        return NULL;
    }
    PyObject *indices = PySequence_Fast(indices_obj, "indices must be a sequence of arrays");
    if (indices == NULL) {
        Py_DECREF(tables);
        return NULL;
    }
    PyObject *result = NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(tables);
    Lookup *lookups = NULL;
    Py_buffer *views = NULL;
    Py_buffer out;
    Py_ssize_t taken = 0;
    if (n != PySequence_Fast_GET_SIZE(indices) || n > MAX_TABLES) {
        PyErr_Format(PyExc_ValueError, "%zd tables and %zd index arrays (at most %d)", n,
                     PySequence_Fast_GET_SIZE(indices), MAX_TABLES);
        goto done;
    }
    if (start < 0 || stop < start) {
        PyErr_Format(PyExc_ValueError, "need 0 <= start <= stop, got %zd, %zd", start, stop);
        goto done;
    }
    lookups = PyMem_Calloc((size_t)(n ? n : 1), sizeof(Lookup));
    views = PyMem_Calloc((size_t)(2 * n + 1), sizeof(Py_buffer));
    if (lookups == NULL || views == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    taken = take_lookups(tables, indices, n, stop, lookups, views);
    if (taken < 0) {
        taken = -1 - taken;
        goto done;
    }
    if (take_buffer(out_obj, &out, 1, "f", "out", "float32") < 0) {
        goto done;
    }
    if (out.len / 4 < stop) {
        PyErr_Format(PyExc_ValueError, "out has %zd entries, fewer than stop (%zd)", out.len / 4, stop);
        PyBuffer_Release(&out);
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    sum_blocks(lookups, n, (float *)out.buf, start, stop);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&out);
    result = Py_NewRef(Py_None);
done:
    if (views != NULL) {
        release_all(views, taken);
    }
    PyMem_Free(views);
    PyMem_Free(lookups);
    Py_DECREF(tables);
    Py_DECREF(indices);
    return result;
}

static void sum_row_entries(const float *x, const int32_t *cols, Py_ssize_t m, Py_ssize_t k, float *out)
{
    for (Py_ssize_t i = 0; i < m; i++) {
        const int32_t *row = cols + i * k;
        float s = 0.0f;
        for (Py_ssize_t j = 0; j < k; j++) {
            s += x[row[j]];
        }
        out[i] = s;
    }
}

static PyObject *sum_rows(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *x_obj, *cols_obj, *out_obj;
    if (!PyArg_ParseTuple(args, "OOO", &x_obj, &cols_obj, &out_obj)) {
        return NULL;
    }
    Py_buffer x, cols, out;
    if (take_buffer(x_obj, &x, 0, "f", "x", "float32") < 0) {
        return NULL;
    }
    if (take_buffer(cols_obj, &cols, 0, "i", "cols", "int32") < 0) {
        PyBuffer_Release(&x);
        return NULL;
    }
    if (take_buffer(out_obj, &out, 1, "f", "out", "float32") < 0) {
        PyBuffer_Release(&cols);
        PyBuffer_Release(&x);
        return NULL;
    }
    PyObject *result = NULL;
    if (cols.ndim != 2) {
        PyErr_SetString(PyExc_TypeError, "cols must be an int32 array of shape (m, k)");
    } else if (out.len / 4 < cols.shape[0]) {
        PyErr_Format(PyExc_ValueError, "out has %zd entries for %zd rows", out.len / 4, cols.shape[0]);
    } else {
        Py_BEGIN_ALLOW_THREADS
        sum_row_entries((const float *)x.buf, (const int32_t *)cols.buf, cols.shape[0], cols.shape[1],
                        (float *)out.buf);
        Py_END_ALLOW_THREADS
        result = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&out);
    PyBuffer_Release(&cols);
    PyBuffer_Release(&x);
    return result;
}

static PyMethodDef methods[] = {
    {"sum_lookups", sum_lookups, METH_VARARGS,
     "sum_lookups(tables, indices, out, start, stop): out[i] = sum_p tables[p][indices[p][i]], in pair order."},
    {"sum_rows", sum_rows, METH_VARARGS,
     "sum_rows(x, cols, out): out[i] = sum_j x[cols[i, j]], in column order."},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "gather_loops",
    "Compiled loops of dynarray_ros.acoustics.likelihood_gather (see the C file's header).", -1, methods,
    NULL, NULL, NULL, NULL
};

PyMODINIT_FUNC PyInit_gather_loops(void)
{
    return PyModule_Create(&module);
}
