/* sync.c: the plant side's end of a rehearsal's step, in C.  Python twin: testbench/hil/hil.py
   (SyncSender.sample and send).

   SyncFrame(port, frame, frames, sender, bits, receivers, bitrate, t0_ns, h_ns, loads): after
   each step, what each bus carried over the last WINDOW steps (the port's float64 bit counts,
   `bits`) against its bit rate, a step in which no receiver of `receivers` (RxFrames) counted a
   new frame counted late (once one had), then SYNC(t) made from TxFrame `frame` (its counter and
   SecOC's freshness its own), put on UdpPort `port` unaccounted with the step's other frames,
   the port flushed for that step, and (SYNC, "can0", sender) appended to the log's list
   `frames`.  step(k, t_ns) -> 1 where a bus's window went over its capacity (loads[b] its load
   then, else 0: Python says the overload), else 0; send(t_ns, step) sends SYNC alone (step -1:
   to every peer now).  The step ending at t0 + h (the warm-up's) counts no load. */
#include "speedups.h"
#include <math.h>
#include <time.h>

#define SYNC_WINDOW 10 /* SyncSender.WINDOW */
#define SYNC_BUSES 16

typedef struct {
    PyObject_HEAD
    PyObject *port, *frame, *frames, *sender, *receivers, *channel, *bus;
    Py_buffer bits, loads;
    int have_bits, have_loads, nbus;
    double bitrate;
    long long t0, h, late, overloads, last_received;
    int commanded;
    double seen[SYNC_BUSES], ring[SYNC_BUSES][SYNC_WINDOW + 1], total[SYNC_BUSES];
    int count[SYNC_BUSES], head[SYNC_BUSES];
} SyncFrame;

static int SyncFrame_traverse(SyncFrame *self, visitproc visit, void *arg) {
    TB_VISIT(self->port, self->frame, self->frames, self->sender, self->receivers, self->channel, self->bus);
    TB_VISIT_BUFFER(self->bits, self->have_bits);
    TB_VISIT_BUFFER(self->loads, self->have_loads);
    return 0;
}

static int SyncFrame_clear(SyncFrame *self) {
    TB_CLEAR(self->port, self->frame, self->frames, self->sender, self->receivers, self->channel, self->bus);
    tb_release_buffer(&self->bits, &self->have_bits);
    tb_release_buffer(&self->loads, &self->have_loads);
    return 0;
}

TB_GC_DEALLOC(SyncFrame)

static int SyncFrame_init(SyncFrame *self, PyObject *args, PyObject *kw) {
    (void)kw; /* (the C-API signature's) */
    PyObject *port, *frame, *frames, *sender, *bits, *receivers, *loads;
    double bitrate;
    long long t0, h;
    if (!PyArg_ParseTuple(args, "O!O!O!UOO!dLLO", &UdpPortType, &port, &TxFrameType, &frame, &PyList_Type, &frames,
                          &sender, &bits, &PyTuple_Type, &receivers, &bitrate, &t0, &h, &loads))
        return -1;
    SyncFrame_clear(self);
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(receivers); i++)
        if (!Py_IS_TYPE(PyTuple_GET_ITEM(receivers, i), &RxFrameType)) {
            PyErr_SetString(PyExc_TypeError, "SyncFrame: receivers must be RxFrames");
            return -1;
        }
    if (h <= 0 || !(bitrate > 0)) {
        PyErr_SetString(PyExc_ValueError, "SyncFrame: h > 0 and a bit rate > 0");
        return -1;
    }
    if (tb_view8(bits, &self->bits, &self->have_bits, "d", 0, "SyncFrame", "bits") < 0 ||
        tb_view8(loads, &self->loads, &self->have_loads, "d", 0, "SyncFrame", "loads") < 0)
        return -1;
    self->nbus = (int)(self->bits.len / 8);
    if (self->nbus > SYNC_BUSES || self->loads.len != self->bits.len) {
        PyErr_Format(PyExc_ValueError, "SyncFrame: at most %d buses, one load a bus", SYNC_BUSES);
        return -1;
    }
    self->port = Py_NewRef(port), self->frame = Py_NewRef(frame), self->frames = Py_NewRef(frames);
    self->sender = Py_NewRef(sender), self->receivers = Py_NewRef(receivers), self->channel = Py_NewRef(Py_None);
    if (!(self->bus = PyUnicode_InternFromString("can0"))) return -1;
    self->bitrate = bitrate, self->t0 = t0, self->h = h;
    self->late = self->overloads = self->last_received = 0;
    self->commanded = 0;
    const double *now = self->bits.buf;
    for (int b = 0; b < self->nbus; b++) {
        self->seen[b] = now[b], self->total[b] = 0.0, self->count[b] = self->head[b] = 0;
    }
    return 0;
}

/* SYNC(t) with the step's frames, the port flushed for step (-1: every peer now) */
static int sync_send(SyncFrame *self, long long t, long long step) {
    double value = (double)t * 1e-9;
    PyObject *stamp = PyFloat_FromDouble(value);
    if (!stamp) return -1;
    PyObject *msg = txframe_message(self->frame, &value, 1, stamp, self->channel);
    Py_DECREF(stamp);
    if (!msg) return -1;
    if (udpport_send(self->port, msg, 0) < 0 || udpport_flush(self->port, step) < 0) {
        Py_DECREF(msg);
        return -1;
    }
    PyObject *entry = PyTuple_Pack(3, msg, self->bus, self->sender);
    Py_DECREF(msg);
    if (!entry) return -1;
    int rc = PyList_Append(self->frames, entry);
    Py_DECREF(entry);
    return rc;
}

int syncframe_step(PyObject *obj, long long k, long long t) {
    SyncFrame *self = (SyncFrame *)obj;
    (void)k; /* (the step is t's: (t - t0) / h) */
    const double *carried = self->bits.buf;
    double *loads = self->loads.buf;
    int warm_up = t - self->t0 <= self->h, over = 0;
    double capacity = self->bitrate * (double)self->h * 1e-9 * SYNC_WINDOW;
    for (int b = 0; b < self->nbus; b++) {
        double bits = carried[b] - self->seen[b];
        self->seen[b] = carried[b];
        loads[b] = 0.0;
        if (warm_up) continue;
        /* (SyncSender's deque: the newest appended, the oldest dropped once it holds WINDOW + 1) */
        double dropped = 0.0;
        self->ring[b][(self->head[b] + self->count[b]) % (SYNC_WINDOW + 1)] = bits;
        if (self->count[b] == SYNC_WINDOW) {
            dropped = self->ring[b][self->head[b]];
            self->head[b] = (self->head[b] + 1) % (SYNC_WINDOW + 1);
        } else {
            self->count[b] += 1;
        }
        self->total[b] += bits - dropped;
        if (self->total[b] > capacity) {
            self->overloads += 1;
            loads[b] = self->total[b] / capacity;
            over = 1;
        }
    }
    long long received = 0;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(self->receivers); i++)
        received += ((RxFrame *)PyTuple_GET_ITEM(self->receivers, i))->received;
    if (received == self->last_received) {
        if (self->commanded && t > self->t0) self->late += 1;
    } else {
        self->commanded = 1;
    }
    self->last_received = received;
    if (sync_send(self, t, floor_div(t - self->t0, self->h)) < 0) return -1;
    return over;
}

static PyObject *SyncFrame_step(SyncFrame *self, PyObject *args) {
    long long k, t;
    if (!PyArg_ParseTuple(args, "LL", &k, &t)) return NULL;
    if (!self->port) return PyErr_Format(PyExc_RuntimeError, "SyncFrame: not initialised");
    int r = syncframe_step((PyObject *)self, k, t);
    return r < 0 ? NULL : PyLong_FromLong(r);
}

static PyObject *SyncFrame_send(SyncFrame *self, PyObject *args) {
    long long t, step = -1;
    if (!PyArg_ParseTuple(args, "L|L", &t, &step)) return NULL;
    if (!self->port) return PyErr_Format(PyExc_RuntimeError, "SyncFrame: not initialised");
    if (sync_send(self, t, step) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *SyncFrame_rebase(SyncFrame *self, PyObject *Py_UNUSED(ignored)) {
    const double *now = self->bits.buf;
    for (int b = 0; b < self->nbus; b++) self->seen[b] = now[b];
    Py_RETURN_NONE;
}

static PyObject *SyncFrame_windows(SyncFrame *self, PyObject *Py_UNUSED(ignored)) {
    PyObject *out = PyTuple_New(self->nbus);
    for (int b = 0; out && b < self->nbus; b++) {
        PyObject *n = PyLong_FromLong(self->count[b]);
        if (!n) { Py_CLEAR(out); break; }
        PyTuple_SET_ITEM(out, b, n);
    }
    return out;
}

static PyMethodDef SyncFrame_methods[] = {
    {"windows", (PyCFunction)SyncFrame_windows, METH_NOARGS, "windows() -> the steps each bus's window holds"},
    {"step", (PyCFunction)SyncFrame_step, METH_VARARGS, "step(k, t_ns) -> 1 where a bus overloaded: the step's end (see the source)"},
    {"send", (PyCFunction)SyncFrame_send, METH_VARARGS, "send(t_ns, step=-1): SYNC(t) alone, the port flushed for step"},
    {"rebase", (PyCFunction)SyncFrame_rebase, METH_NOARGS, "rebase(): what the buses carried until now is no step's load"},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef SyncFrame_members[] = {
    {"late", T_LONGLONG, offsetof(SyncFrame, late), READONLY, "steps no new command arrived in (once one had)"},
    {"overloads", T_LONGLONG, offsetof(SyncFrame, overloads), READONLY, "windows over a bus's capacity"},
    {NULL, 0, 0, 0, NULL},
};

PyTypeObject SyncFrameType = {
    TB_GC_TYPE(SyncFrame, "SyncFrame(port, frame, frames, sender, bits, receivers, bitrate, t0_ns, h_ns, loads): the plant side's SYNC (see the source)."),
    .tp_methods = SyncFrame_methods,
    .tp_members = SyncFrame_members,
};

/* ---------------------------------------------------------------------------------------------
   SyncWait(port, queue, rx, value, timeout_ns, end_ns): a node's wait for the plant side's SYNC
   before its step (twin: testbench/hil/system_node.py, StepOnSync.before_step).  step(k, t_ns)
   takes the SYNCs the port queued into `queue`, each accepted by RxFrame `rx` (its length, its
   CRC, SecOC's MAC and freshness; the time into value[0], a float64 buffer), the latest one's
   time kept (the SYNC carries microseconds); until it says t, the port is pumped (what this
   node sent leaves first; the wait a ppoll with the GIL released) for up to timeout_ns.  It
   returns 0 once SYNC has said t, and 1 to hand the step to Python (`reason`): 1 a SYNC C did not
   look at (not a python-can Message, another length: it stays in the queue, the ones before it
   taken), 2 nothing came for timeout_ns (the sync_timeout event is Python's), 3 the wall clock
   (CLOCK_MONOTONIC) reached end_ns (-1: none), 4 a SYNC its receiver rejected, taken
   (`rejected`: the receiver's code; its freshness moved, as Python's reader moves it). */
typedef struct {
    PyObject_HEAD
    PyObject *port, *queue, *rx;
    Py_buffer value;
    int have_value, reason, rejected;
    long long latest, timeout, end;
} SyncWait;

static int SyncWait_traverse(SyncWait *self, visitproc visit, void *arg) {
    TB_VISIT(self->port, self->queue, self->rx);
    TB_VISIT_BUFFER(self->value, self->have_value);
    return 0;
}

static int SyncWait_clear(SyncWait *self) {
    TB_CLEAR(self->port, self->queue, self->rx);
    tb_release_buffer(&self->value, &self->have_value);
    return 0;
}

TB_GC_DEALLOC(SyncWait)

static int SyncWait_init(SyncWait *self, PyObject *args, PyObject *kw) {
    (void)kw; /* (the C-API signature's) */
    PyObject *port, *queue, *rx, *value;
    long long timeout, end;
    if (!PyArg_ParseTuple(args, "O!O!O!OLL", &UdpPortType, &port, &PyList_Type, &queue, &RxFrameType, &rx, &value,
                          &timeout, &end))
        return -1;
    SyncWait_clear(self);
    if (timeout <= 0) {
        PyErr_SetString(PyExc_ValueError, "SyncWait: a timeout > 0 ns");
        return -1;
    }
    if (tb_view8(value, &self->value, &self->have_value, "d", 1, "SyncWait", "value") < 0) return -1;
    self->port = Py_NewRef(port), self->queue = Py_NewRef(queue), self->rx = Py_NewRef(rx);
    self->timeout = timeout, self->end = end, self->latest = -1, self->reason = 0;
    return 0;
}

/* the queued SYNCs taken; 1 where one is not C's to look at (it and those after it stay queued),
   4 where its receiver rejected one (taken, `rejected` its code) */
static int take_syncs(SyncWait *self) {
    PyObject *q = self->queue;
    Py_ssize_t n = PyList_GET_SIZE(q), i = 0;
    int stop = 0;
    for (; i < n; i++) {
        PyObject *msg = PyList_GET_ITEM(q, i);
        if (!message_type || !PyObject_TypeCheck(msg, message_type) || !SLOT(msg, M_DATA)) { stop = 1; break; }
        int code = rxframe_accept_wire(self->rx, SLOT(msg, M_DATA));
        if (code == -2) { stop = 1; break; }
        if (code < 0) return -1;
        if (code > 0) { self->rejected = code, stop = 4, i++; break; }
        double t = ((const double *)self->value.buf)[0];
        long long ns = llround(t * 1e6) * 1000;
        if (ns > self->latest) self->latest = ns;
    }
    if (i && PyList_SetSlice(q, 0, i, NULL) < 0) return -1;
    return stop;
}

int syncwait_step(PyObject *obj, long long k, long long t) {
    SyncWait *self = (SyncWait *)obj;
    (void)k; /* (the step is t's) */
    for (;;) {
        /* (a signal's Python handler runs here, as between two bytecodes: frames that keep
           coming, none of them SYNC, never end this loop otherwise) */
        if (PyErr_CheckSignals() < 0) return -1;
        int r = take_syncs(self);
        if (r < 0) return -1;
        if (r) { self->reason = r; return 1; }
        if (self->latest >= t) return 0;
        if (self->end >= 0) {
            struct timespec ts;
            clock_gettime(CLOCK_MONOTONIC, &ts);
            if ((long long)ts.tv_sec * 1000000000LL + ts.tv_nsec >= self->end) { self->reason = 3; return 1; }
        }
        long got = udpport_pump_wait(self->port, (double)t * 1e-9, self->timeout);
        if (got < 0) return -1;
        if (!got) { self->reason = 2; return 1; }
    }
}

static PyObject *SyncWait_step(SyncWait *self, PyObject *args) {
    long long k, t;
    if (!PyArg_ParseTuple(args, "LL", &k, &t)) return NULL;
    if (!self->port) return PyErr_Format(PyExc_RuntimeError, "SyncWait: not initialised");
    int r = syncwait_step((PyObject *)self, k, t);
    return r < 0 ? NULL : PyLong_FromLong(r);
}

static PyMethodDef SyncWait_methods[] = {
    {"step", (PyCFunction)SyncWait_step, METH_VARARGS, "step(k, t_ns) -> 1 where Python takes the step (reason): the wait for SYNC(t)"},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef SyncWait_members[] = {
    {"latest", T_LONGLONG, offsetof(SyncWait, latest), 0, "the latest SYNC's time, ns (-1: none yet)"},
    {"reason", T_INT, offsetof(SyncWait, reason), READONLY, "why step last handed the step to Python (see the source)"},
    {"rejected", T_INT, offsetof(SyncWait, rejected), 0, "the last SYNC its receiver rejected: the code (reason 4; Python sets 0 once said)"},
    {NULL, 0, 0, 0, NULL},
};

PyTypeObject SyncWaitType = {
    TB_GC_TYPE(SyncWait, "SyncWait(port, queue, rx, value, timeout_ns, end_ns): a node's wait for SYNC (see the source)."),
    .tp_methods = SyncWait_methods,
    .tp_members = SyncWait_members,
};
