/*
 * Copyright 2026 dynarray_ros developers
 * Licensed under the Apache License, Version 2.0
 *
 * The one buffer check of the compiled loops (gather_loops.c, level_loops.c, evidence_loops.c): take an
 * object's C-contiguous buffer of an expected element type, or raise a TypeError naming it.
 */

#ifndef DYNARRAY_ROS_BUFFER_CHECKS_H
#define DYNARRAY_ROS_BUFFER_CHECKS_H

#include <Python.h>
#include <string.h>

/* The native item size of a struct format character the loops read (0: not one of them). */
static Py_ssize_t format_itemsize(char code)
{
    switch (code) {
    case 'H':
        return 2;
    case 'f':
    case 'I':
    case 'i':
        return 4;
    case 'd':
        return 8;
    default:
        return 0;
    }
}

/* The format character of a buffer without its byte-order prefix (numpy gives native order); '?' else. */
static char buffer_format(const Py_buffer *view)
{
    const char *f = view->format ? view->format : "B";
    if (*f == '<' || *f == '=' || *f == '@') {
        f++;
    }
    return f[0] != '\0' && f[1] == '\0' ? f[0] : '?';
}

/*
 * Take ``obj``'s C-contiguous buffer (writable when asked) whose items are one of the format characters
 * ``codes``; else release it and raise TypeError "<what> must be a contiguous <kind> array".  0 or -1.
 */
static int take_buffer(PyObject *obj, Py_buffer *view, int writable, const char *codes, const char *what,
                       const char *kind)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        return -1;
    }
    char code = buffer_format(view);
    if (code == '?' || strchr(codes, code) == NULL || format_itemsize(code) != view->itemsize) {
        PyErr_Format(PyExc_TypeError, "%s must be a contiguous %s array", what, kind);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

#endif
