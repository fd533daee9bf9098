/* step.c: one master step.  Python twin: testbench/master.py (Master._loop, _loop_multirate). */
#include "speedups.h"

/* ---------------------------------------------------------------------------------------------
   StepPlan: one master step of Master's loop (master.py _loop and _loop_multirate, its Python
   twins).  plan(k, t_ns) runs, in order, each entry due at step k (a component stepping every
   `every` steps from step `phase`): the transport's receive (an RxNode called directly), the
   input copies inputs[pos] = values[idx], the step (an FmiStepper called directly, its nonzero
   code handed to on_stopped(code, t_ns, span_ns); else step(t_ns, span_ns)), the transmit (a
   TxNode called directly).  Entries: (receive | None, inputs | None, pos, idx, stepper | None,
   step, on_stopped, every, phase, transmit | None), pos and idx sequences of ints. */
typedef struct {
    PyObject *receive, *inputs, *stepper, *step, *on_stopped, *transmit;
    Py_buffer in;
    int have_in;
    Py_ssize_t n_copy, *pos, *idx;
    long long every, phase;
} PlanEntry;

typedef struct {
    PyObject_HEAD
    Py_buffer values;
    int have_values;
    long long h;
    Py_ssize_t n;
    PlanEntry *e;
} StepPlan;

static void StepPlan_clear(StepPlan *self) {
    for (Py_ssize_t i = 0; i < self->n && self->e; i++) {
        PlanEntry *e = &self->e[i];
        Py_XDECREF(e->receive); Py_XDECREF(e->inputs); Py_XDECREF(e->stepper);
        Py_XDECREF(e->step); Py_XDECREF(e->on_stopped); Py_XDECREF(e->transmit);
        if (e->have_in) PyBuffer_Release(&e->in);
        PyMem_Free(e->pos);
        PyMem_Free(e->idx);
    }
    PyMem_Free(self->e);
    self->e = NULL;
    self->n = 0;
    if (self->have_values) PyBuffer_Release(&self->values);
    self->have_values = 0;
}

static int StepPlan_traverse(StepPlan *self, visitproc visit, void *arg) {
    if (self->have_values) Py_VISIT(self->values.obj);
    for (Py_ssize_t i = 0; i < self->n && self->e; i++) {
        PlanEntry *e = &self->e[i];
        Py_VISIT(e->receive);
        Py_VISIT(e->inputs);
        Py_VISIT(e->stepper);
        Py_VISIT(e->step);
        Py_VISIT(e->on_stopped);
        Py_VISIT(e->transmit);
        if (e->have_in) Py_VISIT(e->in.obj);
    }
    return 0;
}

static int StepPlan_tp_clear(StepPlan *self) {
    StepPlan_clear(self); /* no entries left: a call steps nothing */
    return 0;
}

static void StepPlan_dealloc(StepPlan *self) {
    PyObject_GC_UnTrack(self);
    StepPlan_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int float64_buffer(PyObject *o, Py_buffer *b, const char *what) {
    if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) return -1;
    if (b->itemsize != 8 || !b->format || strcmp(b->format, "d") != 0) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_TypeError, "StepPlan: %s must be a float64 array", what);
        return -1;
    }
    return 0;
}

static int int_list(PyObject *o, Py_ssize_t **out, Py_ssize_t *n, Py_ssize_t limit) {
    PyObject *seq = PySequence_Fast(o, "StepPlan: positions must be a sequence");
    if (!seq) return -1;
    *n = PySequence_Fast_GET_SIZE(seq);
    *out = PyMem_Calloc(*n ? *n : 1, sizeof(Py_ssize_t));
    if (!*out) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < *n; i++) {
        Py_ssize_t v = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(seq, i));
        if (v == -1 && PyErr_Occurred()) { Py_DECREF(seq); return -1; }
        if (v < 0 || v >= limit) { Py_DECREF(seq); PyErr_SetString(PyExc_IndexError, "StepPlan: a position outside its buffer"); return -1; }
        (*out)[i] = v;
    }
    Py_DECREF(seq);
    return 0;
}

static int StepPlan_init(StepPlan *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    /* StepPlan(values, h_ns, entries) */
    PyObject *values, *entries;
    long long h;
    if (!PyArg_ParseTuple(args, "OLO!", &values, &h, &PyTuple_Type, &entries)) return -1;
    StepPlan_clear(self);
    if (h <= 0) { PyErr_SetString(PyExc_ValueError, "StepPlan: h must be positive"); return -1; }
    self->h = h;
    if (float64_buffer(values, &self->values, "values") < 0) return -1;
    self->have_values = 1;
    Py_ssize_t n = PyTuple_GET_SIZE(entries);
    self->e = PyMem_Calloc(n ? n : 1, sizeof(PlanEntry));
    if (!self->e) { PyErr_NoMemory(); return -1; }
    self->n = n;
    for (Py_ssize_t i = 0; i < n; i++) {
        PlanEntry *e = &self->e[i];
        PyObject *receive, *inputs, *pos, *idx, *stepper, *step, *stopped, *transmit;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(entries, i), "OOOOOOOLLO", &receive, &inputs, &pos, &idx, &stepper,
                              &step, &stopped, &e->every, &e->phase, &transmit))
            return -1;
        if (e->every < 1 || e->phase < 0 || e->phase >= e->every) {
            PyErr_SetString(PyExc_ValueError, "StepPlan: every >= 1, 0 <= phase < every");
            return -1;
        }
        if (receive != Py_None) e->receive = Py_NewRef(receive);
        if (transmit != Py_None) e->transmit = Py_NewRef(transmit);
        if (stepper != Py_None) {
            if (!Py_IS_TYPE(stepper, &FmiStepperType)) { PyErr_SetString(PyExc_TypeError, "StepPlan: an FmiStepper"); return -1; }
            e->stepper = Py_NewRef(stepper);
        }
        e->step = Py_NewRef(step);
        e->on_stopped = Py_NewRef(stopped);
        if (inputs != Py_None) {
            e->inputs = Py_NewRef(inputs);
            if (float64_buffer(inputs, &e->in, "inputs") < 0) return -1;
            e->have_in = 1;
            Py_ssize_t n_idx;
            if (int_list(pos, &e->pos, &e->n_copy, e->in.len / 8) < 0) return -1;
            if (int_list(idx, &e->idx, &n_idx, self->values.len / 8) < 0) return -1;
            if (n_idx != e->n_copy) { PyErr_SetString(PyExc_ValueError, "StepPlan: one index a position"); return -1; }
        }
    }
    return 0;
}

static inline int call_void(PyObject *r) {
    if (!r) return -1;
    Py_DECREF(r);
    return 0;
}

static PyObject *StepPlan_call(StepPlan *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    long long k, t;
    if (!PyArg_ParseTuple(args, "LL", &k, &t)) return NULL;
    const double *values = (const double *)self->values.buf;
    PyObject *t_obj = NULL;  /* made when a Python call needs it */
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PlanEntry *e = &self->e[i];
        if (e->every != 1 && (k < e->phase || (k - e->phase) % e->every != 0)) continue;
        long long span = e->every * self->h;
        if (e->receive) {
            if (Py_IS_TYPE(e->receive, &RxNodeType)) {
                if (call_void(rxnode_receive((RxNode *)e->receive, t)) < 0) goto fail;
            } else {
                if (!t_obj && !(t_obj = PyLong_FromLongLong(t))) goto fail;
                if (call_void(PyObject_CallOneArg(e->receive, t_obj)) < 0) goto fail;
            }
        }
        if (e->have_in) {
            double *in = (double *)e->in.buf;
            for (Py_ssize_t j = 0; j < e->n_copy; j++) in[e->pos[j]] = values[e->idx[j]];
        }
        if (e->stepper) {
            int s = fmistepper_step((FmiStepper *)e->stepper, (double)t * 1e-9, (double)span * 1e-9);
            if (s && call_void(PyObject_CallFunction(e->on_stopped, "iLL", s, t, span)) < 0) goto fail;
        } else if (call_void(PyObject_CallFunction(e->step, "LL", t, span)) < 0) {
            goto fail;
        }
        if (e->transmit) {
            if (Py_IS_TYPE(e->transmit, &TxNodeType)) {
                TxNode *tx = (TxNode *)e->transmit;
                if (call_void(txnode_emit(tx, floor_div(t - tx->t0, tx->h) + 1)) < 0) goto fail;
            } else {
                if (!t_obj && !(t_obj = PyLong_FromLongLong(t))) goto fail;
                if (call_void(PyObject_CallOneArg(e->transmit, t_obj)) < 0) goto fail;
            }
        }
    }
    Py_XDECREF(t_obj);
    Py_RETURN_NONE;
fail:
    Py_XDECREF(t_obj);
    return NULL;
}

PyTypeObject StepPlanType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.StepPlan",
    .tp_basicsize = sizeof(StepPlan),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)StepPlan_traverse,
    .tp_clear = (inquiry)StepPlan_tp_clear,
    .tp_doc = "StepPlan(values, h_ns, entries): plan(k, t_ns) runs master step k (see the source).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)StepPlan_init,
    .tp_dealloc = (destructor)StepPlan_dealloc,
    .tp_call = (ternaryfunc)StepPlan_call,
};

