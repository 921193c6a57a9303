/*
 * Copyright 2026 dynarray_ros developers
 * Licensed under the Apache License, Version 2.0
 *
 * The compiled loops of level_stack.py: the cell-width levels of pair delay tables.
 *
 *   stack_levels(raws, steps, n_levels, background, sample, outs)
 *       for every pair p: raws[p] a float32 table (n,), outs[p] a writable float32 array (n_levels[p] * n,);
 *       level j of outs[p] is raws[p] max-filtered over +-j * steps[p] entries (the window clamped to the
 *       table, as scipy.ndimage's mode='nearest'), shifted by its background when background is true
 *       (sample: the entries a level's background median is read from, about; level_stack.BACKGROUND_SAMPLE).
 *
 * Level 1 is a clamped window maximum by the van Herk / Gil-Werman scheme (block prefix and suffix maxima of
 * the table extended by its end values: three comparisons per entry whatever the window); every further level
 * is the maximum of the previous one at i - step and i + step (clamped), whose windows overlap and so cover
 * the wider one.  Maxima are exact, so the levels have the bits of filtering each table on its own.
 *
 * Background: level j >= 1 is lowered by median_j - median_0, each the middle order statistic (the
 * (count / 2)-th smallest, as numpy.partition picks it) of the level's entries 0, stride, 2 stride, ... with
 * stride = max(1, n / sample), the subtraction in float32 as numpy does it.
 *
 * NaN: the maximum returns NaN where either entry is NaN, as numpy.maximum does.  The GIL is released for the
 * loops.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#include "buffer_checks.h"

/* more pairs than this is refused */
#define MAX_TABLES 4096

typedef struct {
    const float *raw;
    Py_ssize_t n;
    Py_ssize_t step;
    Py_ssize_t levels;
    float *out;
} Stack;

static inline float max_nan(float a, float b)
{
    return (a > b || a != a) ? a : b;
}

/* out[i] = max(raw[clamp(i - h)] .. raw[clamp(i + h)]); ext, g, hs: scratch of n + 2 h + (2 h + 1) floats */
static void window_max(const float *raw, Py_ssize_t n, Py_ssize_t h, float *out, float *ext, float *g, float *hs)
{
    Py_ssize_t w = 2 * h + 1;
    Py_ssize_t len = n + 2 * h;
    Py_ssize_t padded = (len + w - 1) / w * w;
    for (Py_ssize_t k = 0; k < padded; k++) {
        Py_ssize_t i = k - h;
        ext[k] = raw[i < 0 ? 0 : (i >= n ? n - 1 : i)];
    }
    for (Py_ssize_t b = 0; b < padded; b += w) {
        g[b] = ext[b];
        for (Py_ssize_t k = b + 1; k < b + w; k++) {
            g[k] = max_nan(g[k - 1], ext[k]);
        }
        hs[b + w - 1] = ext[b + w - 1];
        for (Py_ssize_t k = b + w - 2; k >= b; k--) {
            hs[k] = max_nan(hs[k + 1], ext[k]);
        }
    }
    /* the window ext[i .. i + w - 1] spans at most two blocks: the suffix of one, the prefix of the next */
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = max_nan(hs[i], g[i + w - 1]);
    }
}

/* next[i] = max(prev[clamp(i - s)], prev[clamp(i + s)]) */
static void widen(const float *prev, Py_ssize_t n, Py_ssize_t s, float *next)
{
    Py_ssize_t lo = s < n ? s : n;
    Py_ssize_t hi = n - s > lo ? n - s : lo;
    for (Py_ssize_t i = 0; i < lo; i++) {
        next[i] = max_nan(prev[0], prev[i + s < n ? i + s : n - 1]);
    }
    for (Py_ssize_t i = lo; i < hi; i++) {
        next[i] = max_nan(prev[i - s], prev[i + s]);
    }
    for (Py_ssize_t i = hi; i < n; i++) {
        next[i] = max_nan(prev[i - s], prev[n - 1]);
    }
}

static void swap(float *a, float *b)
{
    float t = *a;
    *a = *b;
    *b = t;
}

/* the k-th smallest of v[0..m) (v reordered): Hoare's selection */
static float select_kth(float *v, Py_ssize_t m, Py_ssize_t k)
{
    Py_ssize_t lo = 0, hi = m - 1;
    while (lo < hi) {
        float pivot = v[lo + (hi - lo) / 2];
        Py_ssize_t i = lo, j = hi;
        while (i <= j) {
            while (v[i] < pivot) {
                i++;
            }
            while (v[j] > pivot) {
                j--;
            }
            if (i <= j) {
                swap(&v[i], &v[j]);
                i++;
                j--;
            }
        }
        if (k <= j) {
            hi = j;
        } else if (k >= i) {
            lo = i;
        } else {
            break;
        }
    }
    return v[k];
}

static float level_median(const float *level, Py_ssize_t n, Py_ssize_t spread, float *sample)
{
    Py_ssize_t stride = n / spread > 1 ? n / spread : 1;
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; i < n; i += stride) {
        sample[m++] = level[i];
    }
    return select_kth(sample, m, m / 2);
}

static void stack_one(const Stack *st, int background, Py_ssize_t spread, float *scratch)
{
    Py_ssize_t n = st->n, s = st->step;
    memcpy(st->out, st->raw, sizeof(float) * (size_t)n);
    if (st->levels < 2) {
        return;
    }
    Py_ssize_t w = 2 * s + 1;
    Py_ssize_t room = n + 2 * s + w;
    window_max(st->raw, n, s, st->out + n, scratch, scratch + room, scratch + 2 * room);
    for (Py_ssize_t j = 2; j < st->levels; j++) {
        widen(st->out + (j - 1) * n, n, s, st->out + j * n);
    }
    if (!background) {
        return;
    }
    float *sample = scratch;
    float base = level_median(st->out, n, spread, sample);
    for (Py_ssize_t j = 1; j < st->levels; j++) {
        float *level = st->out + j * n;
        float shift = level_median(level, n, spread, sample) - base;
        for (Py_ssize_t i = 0; i < n; i++) {
            level[i] = level[i] - shift;
        }
    }
}

/* Take pair p's buffers into views[2p], views[2p + 1] and describe it in st; returns buffers taken. */
static int take_pair(PyObject *raws, PyObject *steps, PyObject *levels, PyObject *outs, Py_ssize_t p,
                     Py_buffer *views, Stack *st)
{
    Py_ssize_t step = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(steps, p));
    Py_ssize_t n_levels = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(levels, p));
    if (PyErr_Occurred()) {
        return 0;
    }
    if (step < 0 || n_levels < 1) {
        PyErr_Format(PyExc_ValueError, "pair %zd: step %zd and n_levels %zd (need >= 0 and >= 1)", p, step,
                     n_levels);
        return 0;
    }
    if (take_buffer(PySequence_Fast_GET_ITEM(raws, p), &views[0], 0, "f", "every table", "float32") < 0) {
        return 0;
    }
    if (take_buffer(PySequence_Fast_GET_ITEM(outs, p), &views[1], 1, "f", "every out", "float32") < 0) {
        return 1;
    }
    Py_ssize_t n = views[0].len / 4;
    if (n < 1 || views[1].len / 4 != n_levels * n) {
        PyErr_Format(PyExc_ValueError, "pair %zd: a table of %zd entries and %zd levels needs an out of %zd, "
                     "got %zd", p, n, n_levels, n_levels * n, views[1].len / 4);
        return 2;
    }
    st->raw = (const float *)views[0].buf;
    st->n = n;
    st->step = step;
    st->levels = n_levels;
    st->out = (float *)views[1].buf;
    return -2;
}

/* The scratch floats pair st needs: the extended table and its block maxima, or the median's sample. */
static Py_ssize_t scratch_need(const Stack *st)
{
    Py_ssize_t w = 2 * st->step + 1;
    Py_ssize_t room = st->n + 2 * st->step + w;
    return 3 * room > st->n ? 3 * room : st->n;
}

static PyObject *stack_levels(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *raws_o, *steps_o, *levels_o, *outs_o;
    int background;
    Py_ssize_t spread;
    if (!PyArg_ParseTuple(args, "OOOpnO", &raws_o, &steps_o, &levels_o, &background, &spread, &outs_o)) {
        return NULL;
    }
    if (spread < 1) {
        PyErr_Format(PyExc_ValueError, "sample must be >= 1, got %zd", spread);
        return NULL;
    }
    PyObject *seqs[4] = {NULL, NULL, NULL, NULL};
    PyObject *objs[4] = {raws_o, steps_o, levels_o, outs_o};
    PyObject *result = NULL;
    Py_buffer *views = NULL;
    Stack *stacks = NULL;
    float *scratch = NULL;
    Py_ssize_t taken = 0, n = 0;
    for (int k = 0; k < 4; k++) {
        seqs[k] = PySequence_Fast(objs[k], "stack_levels takes sequences");
        if (seqs[k] == NULL) {
            goto done;
        }
    }
    n = PySequence_Fast_GET_SIZE(seqs[0]);
    for (int k = 1; k < 4; k++) {
        if (PySequence_Fast_GET_SIZE(seqs[k]) != n) {
            PyErr_SetString(PyExc_ValueError, "raws, steps, n_levels and outs must have one entry per pair");
            goto done;
        }
    }
    if (n > MAX_TABLES) {
        PyErr_Format(PyExc_ValueError, "%zd pairs (at most %d)", n, MAX_TABLES);
        goto done;
    }
    views = PyMem_Calloc((size_t)(2 * n + 1), sizeof(Py_buffer));
    stacks = PyMem_Calloc((size_t)(n + 1), sizeof(Stack));
    if (views == NULL || stacks == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Py_ssize_t need = 1;
    for (Py_ssize_t p = 0; p < n; p++) {
        int got = take_pair(seqs[0], seqs[1], seqs[2], seqs[3], p, &views[2 * p], &stacks[p]);
        if (got != -2) {
            taken = 2 * p + got;
            goto done;
        }
        taken = 2 * p + 2;
        Py_ssize_t k = scratch_need(&stacks[p]);
        need = k > need ? k : need;
    }
    scratch = PyMem_Malloc(sizeof(float) * (size_t)need);
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t p = 0; p < n; p++) {
        stack_one(&stacks[p], background, spread, scratch);
    }
    Py_END_ALLOW_THREADS
    result = Py_NewRef(Py_None);
done:
    for (Py_ssize_t k = 0; k < taken; k++) {
        PyBuffer_Release(&views[k]);
    }
    PyMem_Free(scratch);
    PyMem_Free(stacks);
    PyMem_Free(views);
    for (int k = 0; k < 4; k++) {
        Py_XDECREF(seqs[k]);
    }
    return result;
}

static PyMethodDef methods[] = {
    {"stack_levels", stack_levels, METH_VARARGS,
     "stack_levels(raws, steps, n_levels, background, sample, outs): each pair's max-filtered levels."},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "level_loops",
    "Compiled loops of dynarray_ros.acoustics.level_stack (see the C file's header).", -1, methods,
    NULL, NULL, NULL, NULL
};

PyMODINIT_FUNC PyInit_level_loops(void)
{
    return PyModule_Create(&module);
}
