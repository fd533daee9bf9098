/* rx.c: the frames a CAN node receives, in C.  Python twins: testbench/can/codec.py
   (compile_receiver: decode, E2E checks, SecOC's verify) and testbench/can/node.py
   (CanNode.receive and _take): RxFrame (decode into the input buffer, the checks) and RxNode (a
   node's receive hook: its sources drained through its RxFrames, then the watchdog). */
#include "speedups.h"

/* ---------------------------------------------------------------------------------------------
   RxFrame */

static int RxFrame_traverse(RxFrame *self, visitproc visit, void *arg) {
    TB_VISIT_BUFFER(self->inputs, self->have_inputs);
    return 0;
}

static int RxFrame_clear(RxFrame *self) {
    tb_release_buffer(&self->inputs, &self->have_inputs);
    return 0;
}

TB_GC_DEALLOC_OWNING(RxFrame, sig)

static int RxFrame_init(RxFrame *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    /* (dlc, signals, counter | None, checksum_byte | -1, crc_seed, inputs[, secoc | None]) */
    int dlc, checksum_byte, crc_seed;
    PyObject *signals, *counter, *inputs, *sec = NULL;
    if (!PyArg_ParseTuple(args, "iOOiiO|O", &dlc, &signals, &counter, &checksum_byte, &crc_seed, &inputs, &sec))
        return -1;
    if (!configured) { PyErr_SetString(PyExc_RuntimeError, "_speedups.configure() first"); return -1; }
    if (parse_layout(&self->L, dlc, counter, checksum_byte, crc_seed) < 0) return -1;
    if (parse_secoc(&self->L, sec) < 0) return -1;
    if (parse_signals(signals, &self->sig, &self->nsig, 1, dlc) < 0) return -1;
    if (self->nsig > 64) { PyErr_SetString(PyExc_ValueError, "at most 64 signals a frame"); return -1; }
    if (PyObject_GetBuffer(inputs, &self->inputs, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) return -1;
    self->have_inputs = 1;
    if (self->inputs.itemsize != 8 || !self->inputs.format || strcmp(self->inputs.format, "d") != 0) {
        PyErr_SetString(PyExc_TypeError, "the input buffer must be float64");
        return -1;
    }
    for (int i = 0; i < self->nsig; i++)
        if (self->sig[i].src < 0 || self->sig[i].src >= self->inputs.len / 8) {
            PyErr_SetString(PyExc_IndexError, "destination outside the input buffer");
            return -1;
        }
    self->last_counter = -1;
    self->fv_last = -1;
    return 0;
}

/* a message's payload (bytearray or bytes) and its length, or NULL for anything else */
static inline const uint8_t *payload_of(PyObject *data, Py_ssize_t *len) {
    if (PyByteArray_CheckExact(data)) {
        *len = PyByteArray_GET_SIZE(data);
        return (const uint8_t *)PyByteArray_AS_STRING(data);
    }
    if (PyBytes_CheckExact(data)) {
        *len = PyBytes_GET_SIZE(data);
        return (const uint8_t *)PyBytes_AS_STRING(data);
    }
    return NULL;
}

/* a received signal's physical value, as compile_decoder computes it */
static double exact_quotient(long long v, double divisor);

static inline double signal_value(const Signal *s, const uint8_t *d) {
    uint64_t raw = (window_get(d, &s->at) >> s->at.shift) & s->mask;
    long long v = (long long)raw;  /* (a 64-bit signal: its two's complement, as the word holds it) */
    if (s->is_signed && s->length < 64 && (raw >> (s->length - 1)) & 1) v -= (long long)(1ull << s->length);
    double y;
    if (s->mode == 0) y = (double)v;
    else if (s->mode == 1) y = (v > (1ll << 53) || v < -(1ll << 53)) ? exact_quotient(v, s->divisor) : (double)v / s->divisor;
    else y = (double)v * s->scale;
    if (s->offset != 0.0) y = y + s->offset;
    return y;
}

/* v / divisor correctly rounded, as Python's int / int is (codec.py divides the raw integer by the
   step's integer reciprocal): a raw value over 2^53 is no double, so (double)v / divisor rounds
   twice; Python's own division does it (a rare value: 9e6 units at 1e-9) */
static double exact_quotient(long long v, double divisor) {
    PyObject *a = PyLong_FromLongLong(v), *b = PyLong_FromDouble(divisor), *q = NULL;
    double y = NAN;
    if (a && b) q = PyNumber_TrueDivide(a, b);
    if (q) y = PyFloat_AsDouble(q);
    Py_XDECREF(a); Py_XDECREF(b); Py_XDECREF(q);
    if (PyErr_Occurred()) PyErr_Clear();  /* (no error can arise from two finite ints; NaN if one did) */
    return y;
}

/* 0 ok (values written), 1 bad checksum, 2 repeated counter, 3 out of range, 4 MAC, 5 not fresh
   (SecOC, checked first: nothing else is looked at), as codec.FrameCodec.compile_receiver's accept */
static int accept_core(RxFrame *r, const uint8_t *d) { /* d: the frame's wire bytes */
    const Layout *L = &r->L;
    if (L->sec.on) {
        long long n;
        int c = secoc_verify(L, d, r->fv_last, &n);
        if (c) return c;
        r->fv_last = n;
    }
    double x[64];
    int in_range = 1;
    for (int i = 0; i < r->nsig && i < 64; i++) {
        const Signal *s = &r->sig[i];
        double y = signal_value(s, d);
        x[i] = y;
        if (s->has_range && !(s->minimum <= y && y <= s->maximum)) in_range = 0;
    }
    long long cnt = -1;
    if (L->has_counter) cnt = (long long)((window_get(d, &L->counter_at) >> L->counter_at.shift) & L->counter_mask);
    if (L->protected_ && crc_of(L, d) != d[L->checksum_byte]) return 1;
    if (L->has_counter) {
        long long last = r->last_counter;
        r->last_counter = cnt;
        if (last >= 0) {
            long long gap = (cnt - last) & (long long)L->counter_mask;
            if (gap != 1) {
                if (gap == 0) return 2;
                r->lost += gap - 1;
            }
        }
    }
    if (!in_range) return 3;
    if (!r->have_inputs) return 0; /* cleared by the collector: nothing left to write into */
    double *inputs = (double *)r->inputs.buf;
    for (int i = 0; i < r->nsig && i < 64; i++) inputs[r->sig[i].src] = x[i];
    return 0;
}

/* accept(data) for C callers (sync.c's SyncWait): the code, -2 for data of another length than
   the frame's wire length (nothing looked at), -1 with an exception set */
int rxframe_accept_wire(PyObject *rx, PyObject *data) {
    if (!Py_IS_TYPE(rx, &RxFrameType)) { PyErr_SetString(PyExc_TypeError, "an RxFrame"); return -1; }
    RxFrame *self = (RxFrame *)rx;
    Py_buffer b;
    if (PyObject_GetBuffer(data, &b, PyBUF_SIMPLE) < 0) return -1;
    int code = b.len != wire_of(&self->L) ? -2 : accept_core(self, (const uint8_t *)b.buf);
    PyBuffer_Release(&b);
    return code;
}

static PyObject *RxFrame_accept(RxFrame *self, PyObject *arg) {
    Py_buffer b;
    if (PyObject_GetBuffer(arg, &b, PyBUF_SIMPLE) < 0) return NULL;
    if (b.len != wire_of(&self->L)) {
        PyBuffer_Release(&b);
        PyErr_Format(PyExc_ValueError, "accept: %zd bytes, the frame has %d", b.len, wire_of(&self->L));
        return NULL;
    }
    int code = accept_core(self, (const uint8_t *)b.buf);
    PyBuffer_Release(&b);
    return PyLong_FromLong(code);
}

static PyMemberDef RxFrame_members[] = {
    {"last_counter", T_LONGLONG, offsetof(RxFrame, last_counter), 0, "the last counter seen (-1: none yet)"},
    {"lost", T_LONGLONG, offsetof(RxFrame, lost), 0, "frames lost, by the counter's count"},
    {"last_valid", T_LONGLONG, offsetof(RxFrame, last_valid), 0, "step index of the last good frame"},
    {"received", T_LONGLONG, offsetof(RxFrame, received), 0, "good frames"},
    {"fv_last", T_LONGLONG, offsetof(RxFrame, fv_last), 0, "SecOC: the last accepted message counter (-1: none)"},
    {NULL}};

/* A frame's row for /can/signals (viz/topics.py): [t (s), counter, ...] with each signal's
   physical value at its destination column (within width); no end-to-end state is touched.
   Returns t_ns, -1 for a frame failing its checksum, -2 for one this cannot read (not a
   python-can Message of the frame's length: the caller decodes it), -3 for a destination
   outside the row. */
long long decode_row_core(RxFrame *self, PyObject *msg, double *out, Py_ssize_t width) {
    if (!Py_IS_TYPE(msg, message_type)) return -2;
    PyObject *data = SLOT(msg, M_DATA), *ts = SLOT(msg, M_TIMESTAMP);
    if (!data || !ts || !PyFloat_CheckExact(ts)) return -2;
    Py_ssize_t len;
    const uint8_t *d = payload_of(data, &len);
    if (!d || len != wire_of(&self->L)) return -2;
    const Layout *L = &self->L;
    if (L->protected_ && crc_of(L, d) != d[L->checksum_byte]) return -1;
    for (int i = 0; i < self->nsig; i++)
        if (self->sig[i].src < 2 || self->sig[i].src >= width) return -3;
    long long t_ns = (long long)nearbyint(PyFloat_AS_DOUBLE(ts) * 1e9); /* round(), half to even */
    out[0] = (double)t_ns * 1e-9;
    out[1] = L->has_counter ? (double)((window_get(d, &L->counter_at) >> L->counter_at.shift) & L->counter_mask) : -1.0;
    for (int i = 0; i < self->nsig; i++) out[self->sig[i].src] = signal_value(&self->sig[i], d);
    return t_ns;
}

int block_rows(PyObject *block, Py_buffer *b, const char *who) {
    if (PyObject_GetBuffer(block, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE | PyBUF_ND) < 0) return -1;
    if (b->ndim != 2 || b->itemsize != 8 || !b->format || strcmp(b->format, "d") != 0) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_ValueError, "%s: a 2-D float64 block", who);
        return -1;
    }
    return 0;
}

static PyObject *RxFrame_decode_row(RxFrame *self, PyObject *args) {
    /* decode_row(msg, block, row) -> t_ns | -1 | -2, as decode_row_core */
    PyObject *msg, *block;
    Py_ssize_t row;
    if (!PyArg_ParseTuple(args, "OOn", &msg, &block, &row)) return NULL;
    Py_buffer b;
    if (block_rows(block, &b, "decode_row") < 0) return NULL;
    if (row < 0 || row >= b.shape[0]) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_IndexError, "decode_row: a row outside the block");
        return NULL;
    }
    long long t = decode_row_core(self, msg, (double *)b.buf + row * b.shape[1], b.shape[1]);
    PyBuffer_Release(&b);
    if (t == -3) { PyErr_SetString(PyExc_IndexError, "decode_row: a destination outside the row"); return NULL; }
    return PyLong_FromLongLong(t);
}

static PyMethodDef RxFrame_methods[] = {
    {"accept", (PyCFunction)RxFrame_accept, METH_O, "accept(data) -> code"},
    {"decode_row", (PyCFunction)RxFrame_decode_row, METH_VARARGS, "decode_row(msg, block, row) -> t_ns | -1 | -2"},
    {NULL}};

PyTypeObject RxFrameType = {
    TB_GC_TYPE(RxFrame, "A frame a CAN node receives (see the module docstring)."),
    .tp_members = RxFrame_members,
    .tp_methods = RxFrame_methods,
};

/* Messages msgs[start:] through the node's receivers (rx: {id: RxFrame}); a good frame marks
   its receiver valid at step k.  Returns 0 when done, 1 at a frame Python must finish (*index,
   *code, *lost set: code -1 for an ID with no receiver or a wrong DLC, nothing done; else the
   receiver's code with the frame accepted, 0 when only the counter showed a gap, lost being the
   count before), -1 on error.  seq: from PySequence_Fast. */
static int receive_core(PyObject *seq, Py_ssize_t start, PyObject *rx, long long k, Py_ssize_t *index, int *code,
                        long long *lost_before) {
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = start; i < n; i++) {
        PyObject *m = items[i];
        *index = i;
        *code = -1;
        *lost_before = 0;
        if (!Py_IS_TYPE(m, message_type)) return 1;
        PyObject *ident = SLOT(m, M_ID), *data = SLOT(m, M_DATA);
        if (!ident || !data) return 1;
        PyObject *r = PyDict_GetItemWithError(rx, ident);
        if (r == NULL) return PyErr_Occurred() ? -1 : 1;
        if (!Py_IS_TYPE(r, &RxFrameType)) { PyErr_SetString(PyExc_TypeError, "RxFrame expected"); return -1; }
        RxFrame *f = (RxFrame *)r;
        Py_ssize_t len;
        const uint8_t *d = payload_of(data, &len);
        if (!d || len != wire_of(&f->L)) return 1;
        long long lost = f->lost;
        int c = accept_core(f, d);
        if (c == 0) {
            f->last_valid = k;
            f->received += 1;
        }
        if (c || f->lost != lost) { *code = c; *lost_before = lost; return 1; }
    }
    return 0;
}

/* RxNode: a node's receive hook.  node(t_ns) before the step that starts at t_ns (step index
   k = (t - t0) / h) takes every message waiting on each source (a lockstep handle's queue list,
   emptied; or a callable returning the messages) through receive_core; what C cannot finish
   goes to on_anomaly(msg, code, lost_before, k).  Then, for the watchdog node, on_watchdog(k)
   when k is past deadline or the watchdog is tripped (Python keeps both up to date). */

TB_GC_HOLDS(RxNode, sources, rx, on_anomaly, on_watchdog)
TB_GC_DEALLOC(RxNode)

static int RxNode_init(RxNode *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    /* RxNode(sources, rx, t0_ns, h_ns, on_anomaly, watchdog, on_watchdog) */
    PyObject *sources, *rx, *cb, *wcb;
    if (!PyArg_ParseTuple(args, "O!O!LLOpO", &PyTuple_Type, &sources, &PyDict_Type, &rx, &self->t0, &self->h, &cb,
                          &self->watchdog, &wcb))
        return -1;
    if (self->h <= 0) { PyErr_SetString(PyExc_ValueError, "h must be positive"); return -1; }
    Py_XSETREF(self->sources, Py_NewRef(sources));
    Py_XSETREF(self->rx, Py_NewRef(rx));
    Py_XSETREF(self->on_anomaly, Py_NewRef(cb));
    Py_XSETREF(self->on_watchdog, Py_NewRef(wcb));
    return 0;
}

static PyObject *RxNode_call(RxNode *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    long long t;
    if (!PyArg_ParseTuple(args, "L", &t)) return NULL;
    return rxnode_receive(self, t);
}

PyObject *rxnode_receive(RxNode *self, long long t) {
    if (!self->sources) { PyErr_SetString(PyExc_RuntimeError, "RxNode: not initialised or cleared"); return NULL; }
    long long k = floor_div(t - self->t0, self->h);
    for (Py_ssize_t s = 0; s < PyTuple_GET_SIZE(self->sources); s++) {
        PyObject *src = PyTuple_GET_ITEM(self->sources, s), *msgs;
        if (Py_IS_TYPE(src, &UdpPortType)) { /* (a shared bus's port: what arrived into the queues that follow) */
            if (udpport_pump(src, t) < 0) return NULL;
            continue;
        }
        if (PyList_CheckExact(src)) {
            if (PyList_GET_SIZE(src) == 0) continue;
            msgs = PyList_GetSlice(src, 0, PyList_GET_SIZE(src));
            if (!msgs || PyList_SetSlice(src, 0, PyList_GET_SIZE(src), NULL) < 0) { Py_XDECREF(msgs); return NULL; }
        } else {
            PyObject *got = PyObject_CallNoArgs(src);
            if (!got) return NULL;
            msgs = PySequence_Fast(got, "a drain must return a sequence");
            Py_DECREF(got);
            if (!msgs) return NULL;
        }
        Py_ssize_t start = 0, index;
        int code;
        long long lost;
        for (;;) {
            int rc = receive_core(msgs, start, self->rx, k, &index, &code, &lost);
            if (rc < 0) { Py_DECREF(msgs); return NULL; }
            if (rc == 0) break;
            PyObject *r = PyObject_CallFunction(self->on_anomaly, "OiLL", PySequence_Fast_ITEMS(msgs)[index], code,
                                                lost, k);
            if (!r) { Py_DECREF(msgs); return NULL; }
            Py_DECREF(r);
            start = index + 1;
        }
        Py_DECREF(msgs);
    }
    if (self->watchdog && (k > self->deadline || self->tripped)) {
        PyObject *r = PyObject_CallFunction(self->on_watchdog, "L", k);
        if (!r) return NULL;
        Py_DECREF(r);
    }
    Py_RETURN_NONE;
}

static PyMemberDef RxNode_members[] = {
    {"deadline", T_LONGLONG, offsetof(RxNode, deadline), 0, "watchdog: the first step some command may be overdue"},
    {"tripped", T_INT, offsetof(RxNode, tripped), 0, "watchdog: safe torque off is on"},
    {NULL}};

PyTypeObject RxNodeType = {
    TB_GC_TYPE(RxNode, "RxNode(sources, rx, t0_ns, h_ns, on_anomaly, watchdog, on_watchdog): node(t_ns) receives."),
    .tp_call = (ternaryfunc)RxNode_call,
    .tp_members = RxNode_members,
};
