/* fmi.c: an FMU's step in one call.  Python twin: testbench/components/fmu/stepper.py (FmiHotPath). */
#include "speedups.h"

/* ---------------------------------------------------------------------------------------------
   FmiStepper: the three calls of a co-simulation step through the FMU's own functions (resolved
   by FMPy), and the ports of other types (typed()): those inputs converted from the float64
   input buffer and set first when they changed, those outputs got last and written to the
   output buffer as float64.  Returns 0, or stage * 16 + status for the first call that returned
   worse than warning (stage 1 set inputs, 2 do step, 3 get outputs, 4 set and 5 get typed values,
   with the typed call's index times 256 added), or stage 6 (+ index * 256) for a typed input
   that does not fit its type: nothing set, the Python twin (FMUComponent._set_typed) says why. */
typedef int (*fmi2_set_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*fmi2_step_t)(void *, double, double, int);
typedef int (*fmi3_set_t)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*fmi3_step_t)(void *, double, double, bool, bool *, bool *, bool *, double *);

/* a typed call: its type (TYPED_*), FMI function, value references and values, where its
   ports sit in the float64 buffer, and for an input what was last set */
enum { TYPED_FLOAT32, TYPED_INT8, TYPED_UINT8, TYPED_INT16, TYPED_UINT16, TYPED_INT32, TYPED_UINT32, TYPED_INT64,
       TYPED_UINT64, TYPED_BOOL, TYPED_INT, TYPED_INT_BOOL, TYPED_N };

typedef int (*fmi2_typed_t)(void *, const unsigned int *, size_t, void *);
typedef int (*fmi3_typed_t)(void *, const unsigned int *, size_t, void *, size_t);

static void typed_free(Typed *t, int n) {
    for (int i = 0; i < n && t; i++) PyMem_Free(t[i].last);
    PyMem_Free(t);
}

/* every pointer points into what keep owns: cleared, no step from now on (instance NULL) */
TB_GC_HOLDS_GUARDED(FmiStepper, instance, keep)

/* (its own memory is the typed calls' arrays, each with its inputs' last values) */
static void FmiStepper_dealloc(FmiStepper *self) {
    PyObject_GC_UnTrack(self);
    FmiStepper_clear(self);
    typed_free(self->tin, self->ntin);
    typed_free(self->tout, self->ntout);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int FmiStepper_init(FmiStepper *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    /* (version, set, step, get, instance, in_vr, n_in_vr, in, n_in, out_vr, n_out_vr, out, n_out,
        keep): addresses as ints; n_in_vr 0 / n_out_vr 0 skip the set / get call */
    unsigned long long set, step, get, inst, in_vr, in, out_vr, out;
    unsigned long long n_in_vr, n_in, n_out_vr, n_out;
    PyObject *keep;
    if (!PyArg_ParseTuple(args, "iKKKKKKKKKKKKO", &self->version, &set, &step, &get, &inst, &in_vr, &n_in_vr, &in,
                          &n_in, &out_vr, &n_out_vr, &out, &n_out, &keep))
        return -1;
    if (self->version != 2 && self->version != 3) { PyErr_SetString(PyExc_ValueError, "FMI version 2 or 3"); return -1; }
    if (!set || !step || !get || !inst) { PyErr_SetString(PyExc_ValueError, "null FMI pointer"); return -1; }
    self->set = (void *)(uintptr_t)set;
    self->step = (void *)(uintptr_t)step;
    self->get = (void *)(uintptr_t)get;
    self->instance = (void *)(uintptr_t)inst;
    self->in_vr = (const unsigned int *)(uintptr_t)in_vr;
    self->out_vr = (const unsigned int *)(uintptr_t)out_vr;
    self->in = (double *)(uintptr_t)in;
    self->out = (double *)(uintptr_t)out;
    self->n_in_vr = n_in_vr;
    self->n_out_vr = n_out_vr;
    self->n_in = n_in;
    self->n_out = n_out;
    Py_XDECREF(self->keep);
    Py_INCREF(keep);
    self->keep = keep;
    return 0;
}

static int parse_typed(PyObject *seq_in, Typed **out, int *n, int input) {
    /* ((type, fn, vr, nvr, values, n, start), ...): addresses as ints */
    PyObject *seq = PySequence_Fast(seq_in, "typed calls must be a sequence");
    if (!seq) return -1;
    Py_ssize_t count = PySequence_Fast_GET_SIZE(seq);
    Typed *t = PyMem_Calloc(count ? count : 1, sizeof(Typed));
    if (!t) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
    static const double lo[TYPED_N] = {0, -128.0, 0, -32768.0, 0, -2147483648.0, 0, -9223372036854775808.0, 0, 0,
                                       -2147483648.0, 0};
    static const double hi[TYPED_N] = {0, 128.0, 256.0, 32768.0, 65536.0, 2147483648.0, 4294967296.0,
                                       9223372036854775808.0, 18446744073709551616.0, 0, 2147483648.0, 0};
    for (Py_ssize_t i = 0; i < count; i++) {
        Typed *g = &t[i];
        unsigned long long fn, vr, nvr, values, nv;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, i), "iKKKKKn", &g->type, &fn, &vr, &nvr, &values, &nv,
                              &g->start) ||
            g->type < 0 || g->type >= TYPED_N || !fn || !vr || !values || g->start < 0) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "typed: a bad call");
            typed_free(t, (int)count);
            Py_DECREF(seq);
            return -1;
        }
        g->fn = (void *)(uintptr_t)fn;
        g->vr = (const unsigned int *)(uintptr_t)vr;
        g->nvr = nvr;
        g->values = (void *)(uintptr_t)values;
        g->n = nv;
        g->lo = lo[g->type];
        g->hi_excl = hi[g->type];
        if (input && !(g->last = PyMem_Calloc(nv ? nv : 1, sizeof(double)))) {
            typed_free(t, (int)count);
            Py_DECREF(seq);
            PyErr_NoMemory();
            return -1;
        }
    }
    Py_DECREF(seq);
    *out = t;
    *n = (int)count;
    return 0;
}

static PyObject *FmiStepper_typed(FmiStepper *self, PyObject *args) {
    /* typed(inputs, outputs): the typed calls, each (type, fn, vr, nvr, values, n, start); the
       memory stays owned by the keep of the constructor or of a later call (pass it as third) */
    PyObject *ins, *outs, *keep = NULL;
    if (!PyArg_ParseTuple(args, "OO|O", &ins, &outs, &keep)) return NULL;
    Typed *tin = NULL, *tout = NULL;
    int nin = 0, nout = 0;
    if (parse_typed(ins, &tin, &nin, 1) < 0) return NULL;
    if (parse_typed(outs, &tout, &nout, 0) < 0) { typed_free(tin, nin); return NULL; }
    typed_free(self->tin, self->ntin);
    typed_free(self->tout, self->ntout);
    self->tin = tin, self->ntin = nin, self->tout = tout, self->ntout = nout;
    if (keep) {
        PyObject *both = PyTuple_Pack(2, self->keep ? self->keep : Py_None, keep);
        if (!both) return NULL;
        Py_XSETREF(self->keep, both);
    }
    Py_RETURN_NONE;
}

static inline int typed_call(int version, const Typed *g, void *instance) {
    return version == 2 ? ((fmi2_typed_t)g->fn)(instance, g->vr, g->nvr, g->values)
                        : ((fmi3_typed_t)g->fn)(instance, g->vr, g->nvr, g->values, g->n);
}

/* the typed inputs that changed, converted as _set_typed converts them: 0, stage-4 or -6 codes */
static int set_typed(FmiStepper *self) {
    const double *buf = self->in;
    for (int i = 0; i < self->ntin; i++) {
        Typed *g = &self->tin[i];
        const double *src = buf + g->start;
        int same = g->have_last;
        for (size_t j = 0; j < g->n && same; j++) same = src[j] == g->last[j];
        if (same) continue;
        for (size_t j = 0; j < g->n; j++) {
            double x = src[j];
            if (g->type == TYPED_FLOAT32) { ((float *)g->values)[j] = (float)x; continue; }
            if (!isfinite(x)) return 6 * 16 + 256 * i;
            if (g->type == TYPED_BOOL) { ((bool *)g->values)[j] = x != 0.0; continue; }
            if (g->type == TYPED_INT_BOOL) { ((int *)g->values)[j] = x != 0.0; continue; }
            double r = nearbyint(x); /* round half to even, as Python's round() */
            if (r < g->lo || r >= g->hi_excl) return 6 * 16 + 256 * i;
            switch (g->type) {
            case TYPED_INT8: ((int8_t *)g->values)[j] = (int8_t)r; break;
            case TYPED_UINT8: ((uint8_t *)g->values)[j] = (uint8_t)r; break;
            case TYPED_INT16: ((int16_t *)g->values)[j] = (int16_t)r; break;
            case TYPED_UINT16: ((uint16_t *)g->values)[j] = (uint16_t)r; break;
            case TYPED_INT32: ((int32_t *)g->values)[j] = (int32_t)r; break;
            case TYPED_UINT32: ((uint32_t *)g->values)[j] = (uint32_t)r; break;
            case TYPED_INT64: ((int64_t *)g->values)[j] = (int64_t)r; break;
            case TYPED_UINT64: ((uint64_t *)g->values)[j] = (uint64_t)r; break;
            default: ((int *)g->values)[j] = (int)r; break;
            }
        }
        int s = typed_call(self->version, g, self->instance);
        if (s > 1) return 4 * 16 + s + 256 * i;
        memcpy(g->last, src, g->n * sizeof(double));
        g->have_last = 1;
    }
    return 0;
}

static int get_typed(FmiStepper *self) {
    double *buf = self->out;
    for (int i = 0; i < self->ntout; i++) {
        const Typed *g = &self->tout[i];
        int s = typed_call(self->version, g, self->instance);
        if (s > 1) return 5 * 16 + s + 256 * i;
        double *dst = buf + g->start;
        for (size_t j = 0; j < g->n; j++) {
            switch (g->type) {
            case TYPED_FLOAT32: dst[j] = ((float *)g->values)[j]; break;
            case TYPED_INT8: dst[j] = ((int8_t *)g->values)[j]; break;
            case TYPED_UINT8: dst[j] = ((uint8_t *)g->values)[j]; break;
            case TYPED_INT16: dst[j] = ((int16_t *)g->values)[j]; break;
            case TYPED_UINT16: dst[j] = ((uint16_t *)g->values)[j]; break;
            case TYPED_INT32: dst[j] = ((int32_t *)g->values)[j]; break;
            case TYPED_UINT32: dst[j] = ((uint32_t *)g->values)[j]; break;
            case TYPED_INT64: dst[j] = (double)((int64_t *)g->values)[j]; break;
            case TYPED_UINT64: dst[j] = (double)((uint64_t *)g->values)[j]; break;
            case TYPED_BOOL: dst[j] = ((bool *)g->values)[j] ? 1.0 : 0.0; break;
            default: dst[j] = ((int *)g->values)[j]; break; /* fmi2 Integer: the int; fmi2 Boolean: as ctypes reads it */
            }
        }
    }
    return 0;
}

static PyObject *FmiStepper_call(FmiStepper *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    double t, h;
    if (!PyArg_ParseTuple(args, "dd", &t, &h)) return NULL;
    if (!self->instance) { PyErr_SetString(PyExc_RuntimeError, "FmiStepper: not initialised or cleared"); return NULL; }
    return PyLong_FromLong(fmistepper_step(self, t, h));
}

int fmistepper_step(FmiStepper *self, double t, double h) {
    int s;
    if (self->ntin && (s = set_typed(self))) return s;
    if (self->version == 2) {
        if (self->n_in_vr && (s = ((fmi2_set_t)self->set)(self->instance, self->in_vr, self->n_in_vr, self->in)) > 1)
            return 16 + s;
        if ((s = ((fmi2_step_t)self->step)(self->instance, t, h, 1)) > 1) return 32 + s;
        if (self->n_out_vr && (s = ((fmi2_set_t)self->get)(self->instance, self->out_vr, self->n_out_vr, self->out)) > 1)
            return 48 + s;
    } else {
        if (self->n_in_vr &&
            (s = ((fmi3_set_t)self->set)(self->instance, self->in_vr, self->n_in_vr, self->in, self->n_in)) > 1)
            return 16 + s;
        if ((s = ((fmi3_step_t)self->step)(self->instance, t, h, true, &self->event, &self->terminate, &self->early,
                                           &self->last_time)) > 1)
            return 32 + s;
        if (self->n_out_vr &&
            (s = ((fmi3_set_t)self->get)(self->instance, self->out_vr, self->n_out_vr, self->out, self->n_out)) > 1)
            return 48 + s;
    }
    if (self->ntout && (s = get_typed(self))) return s;
    return 0;
}

static PyMethodDef FmiStepper_methods[] = {
    {"typed", (PyCFunction)FmiStepper_typed, METH_VARARGS, "typed(inputs, outputs[, keep]): the calls of the other port types"},
    {NULL}};

PyTypeObject FmiStepperType = {
    TB_GC_TYPE(FmiStepper, "stepper(t, h) -> 0 | stage * 16 + status: set inputs, do step, get outputs."),
    .tp_call = (ternaryfunc)FmiStepper_call,
    .tp_methods = FmiStepper_methods,
};

