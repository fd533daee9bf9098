/* monitors.c: per-sample arithmetic of monitors and the trajectory.  Python twins:
   testbench/metrics.py (TrackingMonitor.sample), testbench/monitors.py (OscillationMonitor's
   rate test), testbench/components/trajectory.py (ExpSquareTrajectory). */
#include "speedups.h"

/* ---------------------------------------------------------------------------------------------
   TrackingErrors(q, q_ref, e, max, sq, band, last_out): over float64 vectors bound once (last_out
   int64), errors(t_ns) does metrics.TrackingMonitor.sample's arithmetic (its Python twin):
   e = q - q_ref, max = maximum(max, |e|) (NaN sticks, as numpy's), sq += e * e, and last_out = t_ns
   where |e| > band. */
typedef struct {
    PyObject_HEAD
    Py_buffer b[7];
    int have;
    Py_ssize_t n;
} TrackingErrors;

static int TrackingErrors_traverse(TrackingErrors *self, visitproc visit, void *arg) {
    for (int i = 0; i < self->have; i++) Py_VISIT(self->b[i].obj);
    return 0;
}

static int TrackingErrors_clear(TrackingErrors *self) {
    for (int i = 0; i < self->have; i++) PyBuffer_Release(&self->b[i]);
    self->have = 0; /* "not bound" from now on */
    return 0;
}

TB_GC_DEALLOC(TrackingErrors)

static int TrackingErrors_init(TrackingErrors *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    PyObject *o[7];
    if (self->have) { PyErr_SetString(PyExc_RuntimeError, "TrackingErrors: bound once"); return -1; }
    if (!PyArg_ParseTuple(args, "OOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6])) return -1;
    for (int i = 0; i < 7; i++) {
        int writable = i >= 2 && i != 5;
        if (PyObject_GetBuffer(o[i], &self->b[i], PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
            return -1;
        self->have = i + 1;
        const char *want = i == 6 ? "q" : "d";
        const char *f = self->b[i].format;
        if (self->b[i].itemsize != 8 || !f || !(strcmp(f, want) == 0 || (i == 6 && strcmp(f, "l") == 0))) {
            PyErr_SetString(PyExc_TypeError, "TrackingErrors: float64 vectors and an int64 one");
            return -1;
        }
        if (i == 0) self->n = self->b[0].len / 8;
        else if (self->b[i].len / 8 != self->n) { PyErr_SetString(PyExc_ValueError, "TrackingErrors: one length"); return -1; }
    }
    return 0;
}

static PyObject *TrackingErrors_call(TrackingErrors *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    long long t;
    if (!PyArg_ParseTuple(args, "L", &t)) return NULL;
    if (self->have != 7) { PyErr_SetString(PyExc_RuntimeError, "TrackingErrors: not bound"); return NULL; }
    const double *q = self->b[0].buf, *qr = self->b[1].buf, *band = self->b[5].buf;
    double *e = self->b[2].buf, *mx = self->b[3].buf, *sq = self->b[4].buf;
    long long *last = self->b[6].buf;
    for (Py_ssize_t j = 0; j < self->n; j++) {
        double ej = q[j] - qr[j], a = fabs(ej);
        e[j] = ej;
        if (isnan(a) || a > mx[j]) mx[j] = a; /* (a NaN max stays: nothing is greater) */
        double s = ej * ej;
        sq[j] = sq[j] + s;
        if (a > band[j]) last[j] = t;
    }
    Py_RETURN_NONE;
}

PyTypeObject TrackingErrorsType = {
    TB_GC_TYPE(TrackingErrors, "TrackingErrors(q, q_ref, e, max, sq, band, last_out): errors(t_ns) (see the source)."),
    .tp_call = (ternaryfunc)TrackingErrors_call,
};

PyObject *exp_square(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
    /* exp_square(out, final, span, alpha, t): out = [final - span e^(-alpha t^2),
       2 alpha t span e^(-alpha t^2)], as components/trajectory.py's _set (its twin) computes them */
    PyObject *o[3];
    double alpha, t;
    if (!PyArg_ParseTuple(args, "OOOdd", &o[0], &o[1], &o[2], &alpha, &t)) return NULL;
    Py_buffer b[3];
    int got = 0;
    for (; got < 3; got++) {
        if (PyObject_GetBuffer(o[got], &b[got], PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (got == 0 ? PyBUF_WRITABLE : 0)) < 0)
            break;
        if (b[got].itemsize != 8 || !b[got].format || strcmp(b[got].format, "d") != 0) {
            PyErr_SetString(PyExc_TypeError, "exp_square: float64 vectors");
            got++;
            break;
        }
    }
    PyObject *result = NULL;
    if (got == 3 && !PyErr_Occurred()) {
        Py_ssize_t n = b[1].len / 8;
        if (b[2].len / 8 != n || b[0].len / 8 != 2 * n) {
            PyErr_SetString(PyExc_ValueError, "exp_square: out has two values a joint");
        } else {
            double decay = exp(-alpha * t * t), rate = 2.0 * alpha * t * decay;
            double *out = b[0].buf;
            const double *f = b[1].buf, *s = b[2].buf;
            for (Py_ssize_t j = 0; j < n; j++) {
                double x = s[j] * decay;
                out[j] = f[j] - x;
                out[n + j] = s[j] * rate;
            }
            result = Py_NewRef(Py_None);
        }
    }
    for (int i = 0; i < got && i < 3; i++) PyBuffer_Release(&b[i]);
    return result;
}

/* ---------------------------------------------------------------------------------------------
   RateWatch: over two float64 vectors v and v_ref bound once, watch() returns the bitmask of the
   joints whose sign(v - v_ref) differs from the last non-zero sign seen (both non-zero), and
   remembers the new signs; as numpy's sign, a NaN rate is a sign of its own (it differs from
   every other).  The Python twin is monitors._RateWatch. */
typedef struct {
    PyObject_HEAD
    const double *v, *ref;
    double *last;
    Py_ssize_t n;
    PyObject *keep;
} RateWatch;

/* v and ref point into what keep owns: cleared, no joint is read from now on (n 0) */
TB_GC_HOLDS_GUARDED(RateWatch, n, keep)
TB_GC_DEALLOC_OWNING(RateWatch, last)

static int RateWatch_init(RateWatch *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    /* (v address, v_ref address, n, keep) */
    unsigned long long v, ref;
    Py_ssize_t n;
    PyObject *keep;
    if (!PyArg_ParseTuple(args, "KKnO", &v, &ref, &n, &keep)) return -1;
    if (n < 0 || n > 63 || !v || !ref) { PyErr_SetString(PyExc_ValueError, "1 to 63 joints, non-null vectors"); return -1; }
    PyMem_Free(self->last);
    self->last = PyMem_Calloc(n ? n : 1, sizeof(double));
    if (!self->last) { PyErr_NoMemory(); return -1; }
    self->v = (const double *)(uintptr_t)v;
    self->ref = (const double *)(uintptr_t)ref;
    self->n = n;
    Py_XDECREF(self->keep);
    Py_INCREF(keep);
    self->keep = keep;
    return 0;
}

static PyObject *RateWatch_call(RateWatch *self, PyObject *args, PyObject *kw) {
    (void)args; (void)kw;  /* (the C-API signature's) */
    unsigned long long turned = 0;
    for (Py_ssize_t j = 0; j < self->n; j++) {
        double r = self->v[j] - self->ref[j];
        double sign = r > 0 ? 1.0 : r < 0 ? -1.0 : r == 0 ? 0.0 : NAN;
        double last = self->last[j];
        if (sign != last && sign != 0.0 && last != 0.0) turned |= 1ULL << j;
        if (sign != 0.0) self->last[j] = sign;
    }
    return PyLong_FromUnsignedLongLong(turned);
}

PyTypeObject RateWatchType = {
    TB_GC_TYPE(RateWatch, "watch() -> bitmask of the joints whose sign(v - v_ref) changed since its last non-zero value."),
    .tp_call = (ternaryfunc)RateWatch_call,
};

/* --------------------------------------------------------------------------------------------- */
