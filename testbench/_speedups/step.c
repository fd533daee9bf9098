/* step.c: one master step.  Python twin: testbench/master.py (Master._loop, _loop_multirate). */
#include "speedups.h"

/* ---------------------------------------------------------------------------------------------
   StepPlan: one master step of Master's loop (master.py _loop and _loop_multirate, its Python
   twins).  plan(k, t_ns) runs, in order, each entry due at step k (a component stepping every
   `every` steps from step `phase`): the transport's receive (an RxNode called directly), the
   input copies inputs[pos] = values[idx], the step (an FmiStepper called directly, its nonzero
   code handed to on_stopped(code, t_ns, span_ns); else step(t_ns, span_ns)), the transmit (a
   TxNode called directly).  Entries: (receive | None, inputs | None, pos, idx, stepper | None,
   step, on_stopped, every, phase, transmit | None), pos and idx sequences of ints.

   plan.run(k0, n, t0_ns, first_before=True) takes master steps k0 .. k0 + n - 1 (step k0 + i at
   t0 + i h) in one call: a stretch of steps whose hooks' Python no step needs (testbench/loops.py,
   its Python twin loop_python).  Around each step it runs the taps set by plan.taps(before,
   after) (StepTaps, taps.c: the before taps ahead of the step, from the second step on only when
   first_before is false, the after taps behind it).  It stops before a step whose before tap
   fired (plan.fired_before, 1 + its index: Python's hooks do that step's part from that tap's
   on; the taps before it did theirs), after the first step where an
   after tap fired (plan.fired: the bitmask of those that did), whose values are not all finite, or in
   which plan.halt() was called (a stop request, a signal's handler: they run inside the stretch,
   from the components' Python or PyErr_CheckSignals), and returns the steps taken; plan.done is
   that count so far, also when a step raised, and plan.now the master's time (Master.t_ns). */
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
    long long done;  /* the steps run() has taken so far (read after it raised) */
    int halt;        /* set by halt(): run() returns after the step it is in */
    PyObject *before, *after;  /* tuples of StepTaps (taps()) */
    unsigned long long fired;  /* the after taps that fired in run()'s last step */
    int fired_before;          /* 1 + the index of the before tap that fired: run() returned before its step (0: none) */
    long long now;             /* in run(): the running step's start, after it its end (plan.now) */
} StepPlan;

/* The entries (with the memory they own), the values and the taps all dropped: no entries left,
   a call steps nothing (init starts from here too). */
static int StepPlan_clear(StepPlan *self) {
    for (Py_ssize_t i = 0; i < self->n && self->e; i++) {
        PlanEntry *e = &self->e[i];
        TB_CLEAR(e->receive, e->inputs, e->stepper, e->step, e->on_stopped, e->transmit);
        tb_release_buffer(&e->in, &e->have_in);
        PyMem_Free(e->pos);
        PyMem_Free(e->idx);
    }
    PyMem_Free(self->e);
    self->e = NULL;
    self->n = 0;
    tb_release_buffer(&self->values, &self->have_values);
    TB_CLEAR(self->before, self->after);
    return 0;
}

static int StepPlan_traverse(StepPlan *self, visitproc visit, void *arg) {
    TB_VISIT_BUFFER(self->values, self->have_values);
    TB_VISIT(self->before, self->after);
    for (Py_ssize_t i = 0; i < self->n && self->e; i++) {
        PlanEntry *e = &self->e[i];
        TB_VISIT(e->receive, e->inputs, e->stepper, e->step, e->on_stopped, e->transmit);
        TB_VISIT_BUFFER(e->in, e->have_in);
    }
    return 0;
}

TB_GC_DEALLOC(StepPlan)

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

/* Master step k at t: each due entry in order (see above); -1 with an exception set. */
static int plan_step(StepPlan *self, long long k, long long t) {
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
        } else {
            /* (a vector call: no format string parsed, no argument tuple built, a step) */
            if (!t_obj && !(t_obj = PyLong_FromLongLong(t))) goto fail;
            PyObject *span_obj = PyLong_FromLongLong(span);
            if (!span_obj) goto fail;
            PyObject *argv[2] = {t_obj, span_obj};
            int bad = call_void(PyObject_Vectorcall(e->step, argv, 2, NULL)) < 0;
            Py_DECREF(span_obj);
            if (bad) goto fail;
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
    return 0;
fail:
    Py_XDECREF(t_obj);
    return -1;
}

static PyObject *StepPlan_call(StepPlan *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    long long k, t;
    if (!PyArg_ParseTuple(args, "LL", &k, &t)) return NULL;
    if (plan_step(self, k, t) < 0) return NULL;
    Py_RETURN_NONE;
}

static int values_finite(const StepPlan *self) {
    const double *x = (const double *)self->values.buf;
    Py_ssize_t n = self->values.len / (Py_ssize_t)sizeof(double);
    for (Py_ssize_t i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

static PyObject *StepPlan_taps(StepPlan *self, PyObject *args) {
    PyObject *before, *after;
    if (!PyArg_ParseTuple(args, "O!O!", &PyTuple_Type, &before, &PyTuple_Type, &after)) return NULL;
    if (PyTuple_GET_SIZE(after) > 64) return PyErr_Format(PyExc_ValueError, "StepPlan.taps: at most 64 after taps");
    for (int side = 0; side < 2; side++) {
        PyObject *taps = side ? after : before;
        for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(taps); i++)
            if (!Py_IS_TYPE(PyTuple_GET_ITEM(taps, i), &StepTapType))
                return PyErr_Format(PyExc_TypeError, "StepPlan.taps: StepTaps");
    }
    Py_XSETREF(self->before, Py_NewRef(before));
    Py_XSETREF(self->after, Py_NewRef(after));
    Py_RETURN_NONE;
}

static PyObject *StepPlan_run(StepPlan *self, PyObject *args) {
    long long k0, n, t0;
    int first_before = 1;
    if (!PyArg_ParseTuple(args, "LLL|p", &k0, &n, &t0, &first_before)) return NULL;
    if (n < 0 || k0 < 0) return PyErr_Format(PyExc_ValueError, "StepPlan.run: k0 and n must be >= 0");
    if (!self->have_values) return PyErr_Format(PyExc_ValueError, "StepPlan.run: not initialized");
    if (n > 0 && (n > LLONG_MAX / self->h || t0 > LLONG_MAX - n * self->h))
        return PyErr_Format(PyExc_OverflowError, "StepPlan.run: the stretch's times overflow 64 bits");
    self->done = 0;
    self->fired = 0;
    self->fired_before = 0;
    self->now = t0;
    Py_ssize_t n_before = self->before ? PyTuple_GET_SIZE(self->before) : 0;
    Py_ssize_t n_after = self->after ? PyTuple_GET_SIZE(self->after) : 0;
    for (long long i = 0; i < n; i++) {
        long long k = k0 + i, t = t0 + i * self->h;
        self->now = t;
        if (i > 0 || first_before)
            for (Py_ssize_t j = 0; j < n_before; j++) {
                int r = steptap_run(PyTuple_GET_ITEM(self->before, j), k, t);
                if (r < 0) return NULL;
                if (r) { /* (Python's hook does this step's part, from this tap's hook on) */
                    self->fired_before = (int)j + 1;
                    return PyLong_FromLongLong(self->done);
                }
            }
        if (plan_step(self, k, t) < 0) return NULL;
        self->done = i + 1;
        self->now = t + self->h;
        for (Py_ssize_t j = 0; j < n_after; j++) {
            int r = steptap_run(PyTuple_GET_ITEM(self->after, j), k, t + self->h);
            if (r < 0) return NULL;
            if (r) self->fired |= 1ULL << j;
        }
        /* (a signal's Python handler runs here, as between two bytecodes: it may call halt()) */
        if (PyErr_CheckSignals() < 0) return NULL;
        if (self->fired || self->halt || !values_finite(self)) break;
    }
    return PyLong_FromLongLong(self->done);
}

static PyObject *StepPlan_halt(StepPlan *self, PyObject *Py_UNUSED(ignored)) {
    self->halt = 1;
    Py_RETURN_NONE;
}

static PyMethodDef StepPlan_methods[] = {
    {"run", (PyCFunction)StepPlan_run, METH_VARARGS,
     "run(k0, n, t0_ns, first_before=True) -> steps taken: steps k0.. in one call, their taps between them"},
    {"taps", (PyCFunction)StepPlan_taps, METH_VARARGS, "taps(before, after): the StepTaps run() runs around each step"},
    {"halt", (PyCFunction)StepPlan_halt, METH_NOARGS, "halt(): the running run() returns after the step it is in"},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef StepPlan_members[] = {
    {"done", T_LONGLONG, offsetof(StepPlan, done), READONLY, "the steps the last run() took (so far, when it raised)"},
    {"fired", T_ULONGLONG, offsetof(StepPlan, fired), READONLY, "the bitmask of the after taps that fired in run()'s last step"},
    {"now", T_LONGLONG, offsetof(StepPlan, now), READONLY, "in run(): the running step's start t_ns, after it its end"},
    {"fired_before", T_INT, offsetof(StepPlan, fired_before), READONLY, "1 + the index of the before tap run() stopped before a step for (0: none)"},
    {NULL, 0, 0, 0, NULL},
};

PyTypeObject StepPlanType = {
    TB_GC_TYPE(StepPlan, "StepPlan(values, h_ns, entries): plan(k, t_ns) runs master step k, plan.run(k0, n, t0_ns) n of them (see the source)."),
    .tp_call = (ternaryfunc)StepPlan_call,
    .tp_methods = StepPlan_methods,
    .tp_members = StepPlan_members,
};

