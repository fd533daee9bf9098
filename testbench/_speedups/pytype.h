/* pytype.h: what every type of the accelerator shares with the others, written once (speedups.h
includes it in each file).

A type holds Python objects, perhaps bound buffers, and memory of its own.  The cycle collector
sees each the same way: traverse visits every object held (a bound buffer's exporter included);
clear drops them, leaving the object inert (its calls raise or do nothing), as the collector may
clear one member of a cycle before the others; dealloc untracks the object, clears it, frees the
memory it owns, then the object itself.  What a type holds stays named at its definition; these
are the fixed parts around it:

  TB_VISIT(x, ...), TB_CLEAR(x, ...)  Py_VISIT, Py_CLEAR each object given (up to 10), in a traverse
                                      or clear a type writes itself (one that holds more than objects)
  TB_VISIT_BUFFER(b, have),           a bound buffer (have: whether b is bound): its exporter visited;
  tb_release_buffer(&b, &have)        released, once
  TB_GC_HOLDS(Name, field, ...)       Name_traverse and Name_clear of a type that holds these objects
  TB_GC_HOLDS_GUARDED(Name, guard, field, ...)   the same, clear zeroing `guard` first: the count or
                                      pointer its calls go by, when it points into what the objects own
  TB_GC_DEALLOC(Name)                 Name_dealloc; _OWNING(Name, field, ...) also PyMem_Frees those
  TB_GC_TYPE(Name, doc)               a type object's fixed fields: its name in the module, size, GC
                                      flags and the three above, made by PyType_GenericNew and Name_init
                                      (TB_GC_TYPE_NO_NEW: made by the C only); what else a type has
                                      (call, methods, members) follows at its definition;
  TB_TYPE_HEAD(Name, doc)             the name, size and doc alone (a type without GC: BusBudget)

None of this is on a per-step path (the collector's and an object's end only); they are macros and
static inline functions: the compiler sees what was written out before. */
#ifndef TESTBENCH_PYTYPE_H
#define TESTBENCH_PYTYPE_H

#include <Python.h>
#include <string.h>

/* M(x) for each of up to 10 arguments */
#define TB_EACH(M, ...)                                                                                         \
    TB_EACH_N_(__VA_ARGS__, TB_EACH10_, TB_EACH9_, TB_EACH8_, TB_EACH7_, TB_EACH6_, TB_EACH5_, TB_EACH4_, TB_EACH3_, \
               TB_EACH2_, TB_EACH1_, )(M, __VA_ARGS__)
#define TB_EACH_N_(_1, _2, _3, _4, _5, _6, _7, _8, _9, _10, N, ...) N
#define TB_EACH1_(M, x) M(x)
#define TB_EACH2_(M, x, ...) M(x) TB_EACH1_(M, __VA_ARGS__)
#define TB_EACH3_(M, x, ...) M(x) TB_EACH2_(M, __VA_ARGS__)
#define TB_EACH4_(M, x, ...) M(x) TB_EACH3_(M, __VA_ARGS__)
#define TB_EACH5_(M, x, ...) M(x) TB_EACH4_(M, __VA_ARGS__)
#define TB_EACH6_(M, x, ...) M(x) TB_EACH5_(M, __VA_ARGS__)
#define TB_EACH7_(M, x, ...) M(x) TB_EACH6_(M, __VA_ARGS__)
#define TB_EACH8_(M, x, ...) M(x) TB_EACH7_(M, __VA_ARGS__)
#define TB_EACH9_(M, x, ...) M(x) TB_EACH8_(M, __VA_ARGS__)
#define TB_EACH10_(M, x, ...) M(x) TB_EACH9_(M, __VA_ARGS__)

#define TB_VISIT_ONE_(x) Py_VISIT(x);
#define TB_CLEAR_ONE_(x) Py_CLEAR(x);
#define TB_VISIT(...) TB_EACH(TB_VISIT_ONE_, __VA_ARGS__)
#define TB_CLEAR(...) TB_EACH(TB_CLEAR_ONE_, __VA_ARGS__)

#define TB_VISIT_BUFFER(b, have) \
    do {                         \
        if (have) Py_VISIT((b).obj); \
    } while (0)

static inline void tb_release_buffer(Py_buffer *b, int *have) {
    if (*have) PyBuffer_Release(b);
    *have = 0;
}

/* A writable contiguous buffer of 8-byte items of struct format `format` ("d": float64) and at
   least min_len of them, held (*have set) until tb_release_buffer; -1 with a TypeError naming
   `who` and `what` (the buffer is held then too: the type's clear releases it). */
static inline int tb_view8(PyObject *o, Py_buffer *b, int *have, const char *format, Py_ssize_t min_len,
                           const char *who, const char *what) {
    if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) return -1;
    *have = 1;
    int ok = b->itemsize == 8 && b->format && b->len / 8 >= min_len &&
             (strcmp(b->format, format) == 0 || (format[0] == 'q' && strcmp(b->format, "l") == 0));
    if (!ok) PyErr_Format(PyExc_TypeError, "%s: %s must be a %s array of %zd or more", who, what,
                          format[0] == 'd' ? "float64" : "int64", min_len);
    return ok ? 0 : -1;
}

#define TB_VISIT_FIELD_(f) Py_VISIT(self->f);
#define TB_CLEAR_FIELD_(f) Py_CLEAR(self->f);
#define TB_FREE_FIELD_(f) PyMem_Free(self->f);

#define TB_GC_HOLDS_(Name, inert, ...)                                  \
    static int Name##_traverse(Name *self, visitproc visit, void *arg) { \
        TB_EACH(TB_VISIT_FIELD_, __VA_ARGS__)                            \
        return 0;                                                        \
    }                                                                    \
    static int Name##_clear(Name *self) {                                \
        inert;                                                           \
        TB_EACH(TB_CLEAR_FIELD_, __VA_ARGS__)                            \
        return 0;                                                        \
    }
#define TB_GC_HOLDS(Name, ...) TB_GC_HOLDS_(Name, (void)self, __VA_ARGS__)
#define TB_GC_HOLDS_GUARDED(Name, guard, ...) TB_GC_HOLDS_(Name, self->guard = 0, __VA_ARGS__)

/* (untracked first: no collection may see it half cleared) */
#define TB_GC_DEALLOC_(Name, owned)                 \
    static void Name##_dealloc(Name *self) {       \
        PyObject_GC_UnTrack(self);                 \
        Name##_clear(self);                        \
        owned                                      \
        Py_TYPE(self)->tp_free((PyObject *)self); \
    }
#define TB_GC_DEALLOC(Name) TB_GC_DEALLOC_(Name, )
#define TB_GC_DEALLOC_OWNING(Name, ...) TB_GC_DEALLOC_(Name, TB_EACH(TB_FREE_FIELD_, __VA_ARGS__))

/* (the module registers each type under the name after its last dot: module.c) */
#define TB_TYPE_HEAD(Name, doc) \
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups." #Name, .tp_basicsize = sizeof(Name), .tp_doc = (doc)
#define TB_GC_TYPE_NO_NEW(Name, doc)                                                                                \
    TB_TYPE_HEAD(Name, doc), .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,                                 \
    .tp_traverse = (traverseproc)Name##_traverse, .tp_clear = (inquiry)Name##_clear,                                \
    .tp_dealloc = (destructor)Name##_dealloc
#define TB_GC_TYPE(Name, doc) \
    TB_GC_TYPE_NO_NEW(Name, doc), .tp_new = PyType_GenericNew, .tp_init = (initproc)Name##_init

#endif
