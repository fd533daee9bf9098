/* taps.c: StepTap, what a hook does each step of a stretch (StepPlan.run) without Python.
   Python twins: the hooks' own per-step code (testbench/loops.py says which; each kind below names
   its twin). */
#include "speedups.h"

/* ---------------------------------------------------------------------------------------------
   StepTap(kind, ...): the per-step part of one observer (or of the transport, before the step),
   run by StepPlan.run after (before) each step of a stretch; its Python part runs only at the
   steps it names (next_step) or where the tap "fires" (hands the step back to Python).
   tap(k, t_ns) runs it once from Python (the return: 1 where it fires, else 0).  Kinds:

   "rows", block, sources, end_times, ends, network | None: the log's per-step row (twin: JsonRows
       .sample): end_times[j] = (t + (ends[j] - 1) h) s, then row `rows` of the 2-D block is
       [t s, t - h s, k, then each source whole]; rows += 1.  Fires where network.frames_unchecked
       is true (the logger checks those frames' IDs in that step).  The block's rows full: an error.
   "call", fn: fn(t_ns) each step (a C TrackingErrors: TrackingMonitor.sample); count, last_t kept.
   "change", buffers: fires where an element of a float64 buffer differs from the last step's
       (CounterEvents.sample compares its counters so).
   "turns", rate_watch, interval_ns, next_ns: where t >= next_ns: next_ns = t + interval, and mask
       = rate_watch(); fires where mask is non-zero (OscillationMonitor.sample).
   "begin", close, buses, network: before the step, network.now_ns = t and close(buses)
       (CanNetwork.begin_step without faults); fires, before it acts, where a bus has frames
       waiting (bus.deferred: arbitration, Python's) or a babbler.
   "pace", clock, want: before the step, the wait for its deadline (a PaceClock, pace.c); fires
       before it acts where want[0] (a float64 buffer) is not 0 (the paced loop has work for its
       slack: Python's hook does the step), and after it waited where the step starts late
       (later than the clock's miss_ns: Python's hook says the miss; the clock waits no more).
   "sync", sync: after the step, the plant side's end of a rehearsal's step (a SyncFrame,
       sync.c); fires where a bus's window went over its capacity.
   "await", wait: before the step, a node's wait for the plant side's SYNC of its time (a
       SyncWait, sync.c); fires where Python must take the step (wait.reason says why).
   "watch", obj, name: fires where obj's attribute name is not what it was at the last step
       (a C member read, no Python run: ForeignDatagrams watches its port's foreign_total). */

enum { TAP_ROWS = 1, TAP_CALL, TAP_CHANGE, TAP_TURNS, TAP_BEGIN, TAP_PACE, TAP_SYNC, TAP_WATCH, TAP_AWAIT };

typedef struct {
    PyObject_HEAD
    int kind;
    PyObject *fn, *arg, *network; /* (what each kind calls, its argument, the network) */
    PyObject *keep;               /* the arrays the buffers are views of */
    Py_buffer *buf;               /* rows: the block, end_times, then the sources; change: the buffers */
    Py_ssize_t n_buf;
    double *last;                 /* change: the last values, buffer after buffer */
    long long *ends;              /* rows: each end_times cell's every */
    Py_ssize_t n_ends, rows, n_last;
    long long h, interval, next_ns, count, last_t, mask;
} StepTap;

static PyObject *str_frames_unchecked, *str_now_ns, *str_deferred, *str_babbler;

static void StepTap_release(StepTap *self) {
    for (Py_ssize_t i = 0; i < self->n_buf && self->buf; i++) PyBuffer_Release(&self->buf[i]);
    PyMem_Free(self->buf);
    self->buf = NULL;
    self->n_buf = 0;
}

static int StepTap_traverse(StepTap *self, visitproc visit, void *arg) {
    TB_VISIT(self->fn, self->arg, self->network, self->keep);
    for (Py_ssize_t i = 0; i < self->n_buf && self->buf; i++) Py_VISIT(self->buf[i].obj);
    return 0;
}

static int StepTap_clear(StepTap *self) {
    StepTap_release(self); /* (no buffers left: a rows or change tap is an error when run) */
    TB_CLEAR(self->fn, self->arg, self->network, self->keep);
    self->kind = 0;
    return 0;
}

TB_GC_DEALLOC_OWNING(StepTap, last, ends)

/* the buffers of a tuple of contiguous float64 arrays into self->buf from `at` on */
static int tap_buffers(StepTap *self, PyObject *arrays, Py_ssize_t at, int writable) {
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(arrays); i++) {
        Py_buffer *b = &self->buf[at + i];
        int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND | (writable ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(arrays, i), b, flags) < 0) return -1;
        self->n_buf = at + i + 1;
        if (b->itemsize != 8 || !b->format || strcmp(b->format, "d") != 0) {
            PyErr_SetString(PyExc_TypeError, "StepTap: contiguous float64 arrays");
            return -1;
        }
    }
    return 0;
}

static int StepTap_init(StepTap *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    StepTap_clear(self);
    PyMem_Free(self->last);
    PyMem_Free(self->ends);
    self->last = NULL;
    self->ends = NULL;
    self->rows = self->count = self->mask = 0;
    self->last_t = -1;
    const char *kind;
    if (PyTuple_GET_SIZE(args) < 1 || !PyUnicode_Check(PyTuple_GET_ITEM(args, 0))) {
        PyErr_SetString(PyExc_TypeError, "StepTap(kind, ...): kind one of rows, call, change, turns, begin");
        return -1;
    }
    kind = PyUnicode_AsUTF8(PyTuple_GET_ITEM(args, 0));
    if (!kind) return -1;
    PyObject *a = NULL, *b = NULL, *c = NULL, *d = NULL;
    if (strcmp(kind, "rows") == 0) {
        PyObject *ends, *network;
        long long h;
        if (!PyArg_ParseTuple(args, "sOO!OO!LO", &kind, &a, &PyTuple_Type, &b, &c, &PyTuple_Type, &ends, &h, &network))
            return -1;
        if (h <= 0) { PyErr_SetString(PyExc_ValueError, "StepTap: h must be positive"); return -1; }
        self->h = h;
        self->buf = PyMem_Calloc(2 + PyTuple_GET_SIZE(b), sizeof(Py_buffer));
        if (!self->buf) { PyErr_NoMemory(); return -1; }
        PyObject *two = PyTuple_Pack(2, a, c);
        if (!two) return -1;
        int bad = tap_buffers(self, two, 0, 1) < 0 || tap_buffers(self, b, 2, 0) < 0;
        Py_DECREF(two);
        if (bad) return -1;
        if (self->buf[0].ndim != 2) { PyErr_SetString(PyExc_ValueError, "StepTap: a 2-D block"); return -1; }
        Py_ssize_t width = 3;
        for (Py_ssize_t i = 2; i < self->n_buf; i++) width += self->buf[i].len / 8;
        if (width != self->buf[0].shape[1]) {
            PyErr_SetString(PyExc_ValueError, "StepTap: the sources do not fill the block's row");
            return -1;
        }
        self->n_ends = PyTuple_GET_SIZE(ends);
        if (self->n_ends != self->buf[1].len / 8) {
            PyErr_SetString(PyExc_ValueError, "StepTap: one end time an every");
            return -1;
        }
        self->ends = PyMem_Calloc(self->n_ends ? self->n_ends : 1, sizeof(long long));
        if (!self->ends) { PyErr_NoMemory(); return -1; }
        for (Py_ssize_t j = 0; j < self->n_ends; j++) {
            self->ends[j] = PyLong_AsLongLong(PyTuple_GET_ITEM(ends, j));
            if (self->ends[j] == -1 && PyErr_Occurred()) return -1;
            if (self->ends[j] < 1) { PyErr_SetString(PyExc_ValueError, "StepTap: every >= 1"); return -1; }
        }
        if (network != Py_None) self->network = Py_NewRef(network);
        self->keep = Py_NewRef(args);
        self->kind = TAP_ROWS;
    } else if (strcmp(kind, "call") == 0) {
        if (!PyArg_ParseTuple(args, "sO", &kind, &a)) return -1;
        if (!PyCallable_Check(a)) { PyErr_SetString(PyExc_TypeError, "StepTap: a callable"); return -1; }
        self->fn = Py_NewRef(a);
        self->kind = TAP_CALL;
    } else if (strcmp(kind, "change") == 0) {
        if (!PyArg_ParseTuple(args, "sO!", &kind, &PyTuple_Type, &a)) return -1;
        self->buf = PyMem_Calloc(PyTuple_GET_SIZE(a) ? PyTuple_GET_SIZE(a) : 1, sizeof(Py_buffer));
        if (!self->buf) { PyErr_NoMemory(); return -1; }
        if (tap_buffers(self, a, 0, 0) < 0) return -1;
        Py_ssize_t n = 0;
        for (Py_ssize_t i = 0; i < self->n_buf; i++) n += self->buf[i].len / 8;
        self->last = PyMem_Calloc(n ? n : 1, sizeof(double));
        if (!self->last) { PyErr_NoMemory(); return -1; }
        self->n_last = n;
        for (Py_ssize_t i = 0, at = 0; i < self->n_buf; at += self->buf[i].len / 8, i++)
            memcpy(self->last + at, self->buf[i].buf, self->buf[i].len);
        self->keep = Py_NewRef(a);
        self->kind = TAP_CHANGE;
    } else if (strcmp(kind, "turns") == 0) {
        long long interval, next_ns;
        if (!PyArg_ParseTuple(args, "sOLL", &kind, &a, &interval, &next_ns)) return -1;
        if (!PyCallable_Check(a) || interval <= 0) {
            PyErr_SetString(PyExc_ValueError, "StepTap: a rate watch and an interval > 0");
            return -1;
        }
        self->fn = Py_NewRef(a);
        self->interval = interval;
        self->next_ns = next_ns;
        self->kind = TAP_TURNS;
    } else if (strcmp(kind, "begin") == 0) {
        if (!PyArg_ParseTuple(args, "sOO!O", &kind, &a, &PyTuple_Type, &b, &d)) return -1;
        if (!PyCallable_Check(a)) { PyErr_SetString(PyExc_TypeError, "StepTap: a callable"); return -1; }
        self->fn = Py_NewRef(a);
        self->arg = Py_NewRef(b);
        self->network = Py_NewRef(d);
        self->kind = TAP_BEGIN;
    } else if (strcmp(kind, "pace") == 0) {
        if (!PyArg_ParseTuple(args, "sO!O", &kind, &PaceClockType, &a, &b)) return -1;
        self->buf = PyMem_Calloc(1, sizeof(Py_buffer));
        if (!self->buf) { PyErr_NoMemory(); return -1; }
        PyObject *one = PyTuple_Pack(1, b);
        if (!one) return -1;
        int bad = tap_buffers(self, one, 0, 0) < 0;
        Py_DECREF(one);
        if (bad) return -1;
        if (self->buf[0].len < 8) { PyErr_SetString(PyExc_ValueError, "StepTap: want has no element"); return -1; }
        self->fn = Py_NewRef(a);
        self->keep = Py_NewRef(b);
        self->kind = TAP_PACE;
    } else if (strcmp(kind, "sync") == 0) {
        if (!PyArg_ParseTuple(args, "sO!", &kind, &SyncFrameType, &a)) return -1;
        self->fn = Py_NewRef(a);
        self->kind = TAP_SYNC;
    } else if (strcmp(kind, "await") == 0) {
        if (!PyArg_ParseTuple(args, "sO!", &kind, &SyncWaitType, &a)) return -1;
        self->fn = Py_NewRef(a);
        self->kind = TAP_AWAIT;
    } else if (strcmp(kind, "watch") == 0) {
        if (!PyArg_ParseTuple(args, "sOU", &kind, &a, &b)) return -1;
        PyObject *now = PyObject_GetAttr(a, b);
        if (!now) return -1;
        self->fn = Py_NewRef(a);
        self->arg = Py_NewRef(b);
        self->keep = now; /* (the value at the last step) */
        self->kind = TAP_WATCH;
    } else {
        PyErr_Format(PyExc_ValueError, "StepTap: no kind %s (rows, call, change, turns, begin, pace, sync, watch, await)", kind);
        return -1;
    }
    return 0;
}

static int tap_rows(StepTap *self, long long k, long long t) {
    Py_buffer *block = &self->buf[0];
    if (self->rows < 0 || self->rows >= block->shape[0]) {
        PyErr_SetString(PyExc_RuntimeError, "StepTap: the row block is full (the logger did not flush it)");
        return -1;
    }
    double *end_times = (double *)self->buf[1].buf;
    for (Py_ssize_t j = 0; j < self->n_ends; j++)
        end_times[j] = (double)(k >= 0 ? t + (self->ends[j] - 1) * self->h : t) * 1e-9;
    Py_ssize_t width = block->shape[1];
    double *out = (double *)block->buf + self->rows * width;
    out[0] = (double)t * 1e-9; /* as snapshot() writes it */
    out[1] = (double)(t - self->h) * 1e-9;
    out[2] = (double)k;
    Py_ssize_t at = 3;
    for (Py_ssize_t i = 2; i < self->n_buf; i++) { /* (the sources: end_times among them) */
        memcpy(out + at, self->buf[i].buf, self->buf[i].len);
        at += self->buf[i].len / 8;
    }
    self->rows += 1;
    if (!self->network) return 0;
    PyObject *flag = PyObject_GetAttr(self->network, str_frames_unchecked);
    if (!flag) return -1;
    int on = PyObject_IsTrue(flag);
    Py_DECREF(flag);
    return on;
}

static int tap_change(StepTap *self) {
    int changed = 0;
    for (Py_ssize_t i = 0, at = 0; i < self->n_buf; i++) {
        const double *now = self->buf[i].buf;
        Py_ssize_t n = self->buf[i].len / 8;
        for (Py_ssize_t j = 0; j < n; j++)
            if (now[j] != self->last[at + j]) { /* (a NaN differs from everything, as in Python) */
                changed = 1;
                self->last[at + j] = now[j];
            }
        at += n;
    }
    return changed;
}

/* One tap at step k (t: the step's end; for "begin", its start): 1 where it fires, 0, -1 on error. */
int steptap_run(PyObject *tap, long long k, long long t) {
    StepTap *self = (StepTap *)tap;
    PyObject *r, *t_obj;
    switch (self->kind) {
    case TAP_ROWS:
        return tap_rows(self, k, t);
    case TAP_CHANGE:
        return tap_change(self);
    case TAP_CALL:
        if (!(t_obj = PyLong_FromLongLong(t))) return -1;
        r = PyObject_CallOneArg(self->fn, t_obj);
        Py_DECREF(t_obj);
        if (!r) return -1;
        Py_DECREF(r);
        self->count += 1;
        self->last_t = t;
        return 0;
    case TAP_TURNS: {
        if (t < self->next_ns) return 0;
        self->next_ns = t + self->interval;
        if (!(r = PyObject_CallNoArgs(self->fn))) return -1;
        long long mask = PyLong_AsLongLong(r);
        Py_DECREF(r);
        if (mask == -1 && PyErr_Occurred()) return -1;
        self->mask = mask;
        return mask != 0;
    }
    case TAP_PACE: {
        if (((const double *)self->buf[0].buf)[0] != 0.0) return 1;
        long long late = paceclock_wait(self->fn, k);
        return late > paceclock_miss(self->fn);
    }
    case TAP_SYNC:
        return syncframe_step(self->fn, k, t);
    case TAP_AWAIT:
        return syncwait_step(self->fn, k, t);
    case TAP_WATCH: {
        PyObject *now = PyObject_GetAttr(self->fn, self->arg);
        if (!now) return -1;
        int same = PyObject_RichCompareBool(now, self->keep, Py_EQ);
        Py_SETREF(self->keep, now);
        return same < 0 ? -1 : !same;
    }
    case TAP_BEGIN:
        for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(self->arg); i++) {
            PyObject *bus = PyTuple_GET_ITEM(self->arg, i);
            PyObject *waiting = PyObject_GetAttr(bus, str_deferred);
            if (!waiting) return -1;
            int busy = PyObject_IsTrue(waiting);
            Py_DECREF(waiting);
            if (busy) return busy; /* (1, or -1 on an error) */
            PyObject *babbler = PyObject_GetAttr(bus, str_babbler);
            if (!babbler) return -1;
            busy = babbler != Py_None;
            Py_DECREF(babbler);
            if (busy) return 1;
        }
        if (!(t_obj = PyLong_FromLongLong(t))) return -1;
        if (PyObject_SetAttr(self->network, str_now_ns, t_obj) < 0) { Py_DECREF(t_obj); return -1; }
        Py_DECREF(t_obj);
        if (!(r = PyObject_CallOneArg(self->fn, self->arg))) return -1;
        Py_DECREF(r);
        return 0;
    default:
        PyErr_SetString(PyExc_RuntimeError, "StepTap: not initialized");
        return -1;
    }
}

static PyObject *StepTap_call(StepTap *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    long long k, t;
    if (!PyArg_ParseTuple(args, "LL", &k, &t)) return NULL;
    int r = steptap_run((PyObject *)self, k, t);
    return r < 0 ? NULL : PyLong_FromLong(r);
}

static PyMemberDef StepTap_members[] = {
    {"rows", T_PYSSIZET, offsetof(StepTap, rows), 0, "rows: the block's rows filled (the logger sets 0 after a flush)"},
    {"count", T_LONGLONG, offsetof(StepTap, count), READONLY, "call: the steps it ran"},
    {"last_t", T_LONGLONG, offsetof(StepTap, last_t), READONLY, "call: the last step's t_ns (-1: none)"},
    {"mask", T_LONGLONG, offsetof(StepTap, mask), READONLY, "turns: the last rate watch's mask"},
    {"next_ns", T_LONGLONG, offsetof(StepTap, next_ns), READONLY, "turns: the next check's time"},
    {NULL, 0, 0, 0, NULL},
};

PyTypeObject StepTapType = {
    TB_GC_TYPE(StepTap, "StepTap(kind, ...): a hook's per-step part in a stretch; tap(k, t_ns) -> fired (see the source)."),
    .tp_call = (ternaryfunc)StepTap_call,
    .tp_members = StepTap_members,
};

int steptap_strings(void) {
    str_frames_unchecked = PyUnicode_InternFromString("frames_unchecked");
    str_now_ns = PyUnicode_InternFromString("now_ns");
    str_deferred = PyUnicode_InternFromString("deferred");
    str_babbler = PyUnicode_InternFromString("babbler");
    return str_frames_unchecked && str_now_ns && str_deferred && str_babbler ? 0 : -1;
}
