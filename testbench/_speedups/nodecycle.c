/* nodecycle.c: the controller node's loop, in C.  Python twin: testbench/hil/node.py
   (ControllerNode.run's loop over the frames it receives).

   NodeCycle(port, inbox, records, sync_id, sync_rx, value, rx, stepper, tx, outputs, period_ns)
   runs a started node's steady state: the frames the UdpPort `port` took are in `inbox` (the
   port's every-frame list, in arrival order; the log's records it keeps in `records`, dropped
   here); each SYNC (ID sync_id) is accepted by RxFrame `sync_rx` (its time into value[0]), each
   frame of dict `rx` (ID -> RxFrame) by its receiver into the FMU's inputs, any other ignored.
   A SYNC at the FMU's time (fmu_t) steps the FMU there by a period through FmiStepper `stepper`,
   then sends each TxFrame of `tx` from the float64 buffer `outputs` (its counter and SecOC's
   freshness its own), all of them one datagram a peer at once.  run(timeout_ns) takes the
   inbox, then pumps the port (a ppoll with the GIL released), until a step is done (0) or
   Python must take over (`reason`):
     1  nothing came for timeout_ns
     2  a frame C did not look at (not a python-can Message, another length than its frame's):
        it and those after it stay in the inbox
     3  a counter gap: the frame of ID gap_id was taken, gap_lost frames were lost before it
     4  a SYNC at another time than fmu_t (t_ns): taken, Python decides (a gap, the past, a run
        starting again)
     5  the step's outputs are not all finite: the FMU stepped at t_ns, Python sends its frames
     6  the FMU's step returned `status` at t_ns (Python's on_stopped says what it means)
     7  frames came for timeout_ns but no SYNC to step on (Python's loop turns: a stop, the
        duration; frames that keep coming never end run otherwise)
     8  a frame its receiver rejected (rejected_id, rejected_code: the receiver's code, 1-5),
        taken (its receiver's counters and freshness moved, as Python's accept moves them), and
        gap_lost frames lost before it (0: none)
   Counts: received (every frame taken), sent (frames sent), steps. */
#include "speedups.h"
#include <math.h>
#include <time.h>

typedef struct {
    PyObject_HEAD
    PyObject *port, *inbox, *records, *sync_rx, *rx, *stepper, *tx;
    Py_buffer value, outputs;
    int have_value, have_outputs, reason, status;
    long long sync_id, period, fmu_t, t_ns, steps, received, sent, gap_id, gap_lost, rejected_id;
    int rejected_code;
} NodeCycle;

static int NodeCycle_traverse(NodeCycle *self, visitproc visit, void *arg) {
    TB_VISIT(self->port, self->inbox, self->records, self->sync_rx, self->rx, self->stepper, self->tx);
    TB_VISIT_BUFFER(self->value, self->have_value);
    TB_VISIT_BUFFER(self->outputs, self->have_outputs);
    return 0;
}

static int NodeCycle_clear(NodeCycle *self) {
    TB_CLEAR(self->port, self->inbox, self->records, self->sync_rx, self->rx, self->stepper, self->tx);
    tb_release_buffer(&self->value, &self->have_value);
    tb_release_buffer(&self->outputs, &self->have_outputs);
    return 0;
}

TB_GC_DEALLOC(NodeCycle)

static int NodeCycle_init(NodeCycle *self, PyObject *args, PyObject *kw) {
    (void)kw; /* (the C-API signature's) */
    PyObject *port, *inbox, *records, *sync_rx, *value, *rx, *stepper, *tx, *outputs;
    long long sync_id, period;
    if (!PyArg_ParseTuple(args, "O!O!O!LO!OO!O!O!OL", &UdpPortType, &port, &PyList_Type, &inbox, &PyList_Type, &records,
                          &sync_id, &RxFrameType, &sync_rx, &value, &PyDict_Type, &rx, &FmiStepperType, &stepper,
                          &PyTuple_Type, &tx, &outputs, &period))
        return -1;
    NodeCycle_clear(self);
    if (period <= 0) {
        PyErr_SetString(PyExc_ValueError, "NodeCycle: a period > 0 ns");
        return -1;
    }
    PyObject *key, *val;
    Py_ssize_t pos = 0;
    while (PyDict_Next(rx, &pos, &key, &val))
        if (!PyLong_Check(key) || !Py_IS_TYPE(val, &RxFrameType)) {
            PyErr_SetString(PyExc_TypeError, "NodeCycle: rx maps frame IDs to RxFrames");
            return -1;
        }
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(tx); i++)
        if (!Py_IS_TYPE(PyTuple_GET_ITEM(tx, i), &TxFrameType)) {
            PyErr_SetString(PyExc_TypeError, "NodeCycle: tx must be TxFrames");
            return -1;
        }
    if (tb_view8(value, &self->value, &self->have_value, "d", 1, "NodeCycle", "value") < 0 ||
        tb_view8(outputs, &self->outputs, &self->have_outputs, "d", 1, "NodeCycle", "outputs") < 0)
        return -1;
    self->port = Py_NewRef(port), self->inbox = Py_NewRef(inbox), self->records = Py_NewRef(records);
    self->sync_rx = Py_NewRef(sync_rx), self->rx = Py_NewRef(rx), self->stepper = Py_NewRef(stepper);
    self->tx = Py_NewRef(tx);
    self->sync_id = sync_id, self->period = period;
    self->fmu_t = self->t_ns = -1;
    self->steps = self->received = self->sent = 0;
    return 0;
}

/* the step's frames from the outputs, sent at once; 5 where an output is not finite */
static int send_step(NodeCycle *self, long long t) {
    const double *out = self->outputs.buf;
    Py_ssize_t n = self->outputs.len / 8;
    for (Py_ssize_t i = 0; i < n; i++)
        if (!isfinite(out[i])) return 5;
    PyObject *stamp = PyFloat_FromDouble((double)t * 1e-9);
    if (!stamp) return -1;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(self->tx); i++) {
        PyObject *msg = txframe_message(PyTuple_GET_ITEM(self->tx, i), out, n, stamp, Py_None);
        if (!msg || udpport_send(self->port, msg, 0) < 0) {
            Py_XDECREF(msg);
            Py_DECREF(stamp);
            return -1;
        }
        Py_DECREF(msg);
        self->sent += 1;
    }
    Py_DECREF(stamp);
    return udpport_flush(self->port, -1);
}

/* the inbox from its start: 0 taken whole (*stepped: a step done), a reason, -1 an error */
static int take_inbox(NodeCycle *self, int *stepped) {
    PyObject *q = self->inbox;
    Py_ssize_t n = PyList_GET_SIZE(q), i = 0;
    int r = 0;
    for (; i < n && !*stepped && !r; i++) {
        PyObject *msg = PyList_GET_ITEM(q, i);
        if (!message_type || !PyObject_TypeCheck(msg, message_type) || !SLOT(msg, M_DATA) || !SLOT(msg, M_ID)) {
            r = 2;
            break;
        }
        long long id = PyLong_AsLongLong(SLOT(msg, M_ID));
        if (id == -1 && PyErr_Occurred()) return -1;
        if (id == self->sync_id) {
            int code = rxframe_accept_wire(self->sync_rx, SLOT(msg, M_DATA));
            if (code == -1) return -1;
            if (code == -2) { r = 2; break; } /* (another length: nothing looked at, Python's) */
            self->received += 1;
            if (code) {
                self->rejected_id = id, self->rejected_code = code, self->gap_lost = 0;
                r = 8;
                continue; /* (taken: i moves past it) */
            }
            long long t = llround(((const double *)self->value.buf)[0] * 1e9);
            self->t_ns = t;
            if (t != self->fmu_t) { r = 4; continue; } /* (taken: i moves past it) */
            int s = fmistepper_step((FmiStepper *)self->stepper, (double)t * 1e-9, (double)self->period * 1e-9);
            self->fmu_t = t + self->period;
            self->steps += 1;
            if (s) { self->status = s; r = 6; continue; }
            int sent = send_step(self, t);
            if (sent < 0) return -1;
            if (sent) { r = sent; continue; }
            *stepped = 1;
            continue;
        }
        PyObject *key = SLOT(msg, M_ID);
        PyObject *receiver = PyDict_GetItemWithError(self->rx, key); /* borrowed */
        if (!receiver) {
            if (PyErr_Occurred()) return -1;
            self->received += 1; /* (a frame of no receiver of this node: ignored, as Python does) */
            continue;
        }
        long long lost = ((RxFrame *)receiver)->lost;
        int code = rxframe_accept_wire(receiver, SLOT(msg, M_DATA));
        if (code == -1) return -1;
        if (code == -2) { r = 2; break; } /* (another length: nothing looked at, Python's) */
        self->received += 1;
        self->gap_id = id;
        self->gap_lost = ((RxFrame *)receiver)->lost - lost;
        if (code) {
            self->rejected_id = id, self->rejected_code = code;
            r = 8;
        } else if (self->gap_lost) {
            r = 3;
        }
    }
    if (i && PyList_SetSlice(q, 0, i, NULL) < 0) return -1;
    return r;
}

static PyObject *NodeCycle_run(NodeCycle *self, PyObject *arg) {
    long long timeout = PyLong_AsLongLong(arg);
    if (timeout == -1 && PyErr_Occurred()) return NULL;
    if (!self->port) return PyErr_Format(PyExc_RuntimeError, "NodeCycle: not initialised");
    if (timeout < 0) return PyErr_Format(PyExc_ValueError, "NodeCycle.run: a timeout >= 0 ns");
    int r = 0, stepped = 0;
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    long long until = (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec + timeout;
    for (;;) {
        if (PyErr_CheckSignals() < 0) return NULL;
        r = take_inbox(self, &stepped);
        if (r < 0) return NULL;
        Py_ssize_t kept = PyList_GET_SIZE(self->records);
        if (kept && PyList_SetSlice(self->records, 0, kept, NULL) < 0) return NULL;
        if (r || stepped) break;
        clock_gettime(CLOCK_MONOTONIC, &ts);
        long long now = (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec;
        if (now >= until) { r = 7; break; }
        long got = udpport_pump_wait(self->port, 0.0, until - now);
        if (got < 0) return NULL;
        if (!got && PyList_GET_SIZE(self->inbox) == 0) { r = 1; break; }
    }
    self->reason = r;
    return PyLong_FromLong(r);
}

static PyMethodDef NodeCycle_methods[] = {
    {"run", (PyCFunction)NodeCycle_run, METH_O, "run(timeout_ns) -> 0 a step done, else why Python takes over (see the source)"},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef NodeCycle_members[] = {
    {"fmu_t", T_LONGLONG, offsetof(NodeCycle, fmu_t), 0, "the FMU's time: the SYNC that steps it next"},
    {"t_ns", T_LONGLONG, offsetof(NodeCycle, t_ns), READONLY, "the last SYNC's time"},
    {"steps", T_LONGLONG, offsetof(NodeCycle, steps), READONLY, "the steps run took"},
    {"received", T_LONGLONG, offsetof(NodeCycle, received), READONLY, "the frames run took"},
    {"sent", T_LONGLONG, offsetof(NodeCycle, sent), READONLY, "the frames run sent"},
    {"reason", T_INT, offsetof(NodeCycle, reason), READONLY, "the last run's return"},
    {"status", T_INT, offsetof(NodeCycle, status), READONLY, "the FMU step's status (reason 6)"},
    {"gap_id", T_LONGLONG, offsetof(NodeCycle, gap_id), READONLY, "the frame whose counter gapped (reason 3)"},
    {"gap_lost", T_LONGLONG, offsetof(NodeCycle, gap_lost), READONLY, "the frames lost before it (reasons 3, 8)"},
    {"rejected_id", T_LONGLONG, offsetof(NodeCycle, rejected_id), READONLY, "the frame its receiver rejected (reason 8)"},
    {"rejected_code", T_INT, offsetof(NodeCycle, rejected_code), READONLY, "the receiver's code (reason 8)"},
    {NULL, 0, 0, 0, NULL},
};

PyTypeObject NodeCycleType = {
    TB_GC_TYPE(NodeCycle, "NodeCycle(port, inbox, records, sync_id, sync_rx, value, rx, stepper, tx, outputs, period_ns): the controller node's loop (see the source)."),
    .tp_methods = NodeCycle_methods,
    .tp_members = NodeCycle_members,
};
