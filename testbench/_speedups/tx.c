/* tx.c: the frames a CAN node sends, in C.  Python twins: testbench/can/codec.py (compile_encoder,
   the E2E counter and CRC, SecOC's protect) and testbench/can/node.py (CanNode.transmit and
   _send_due): TxFrame (a frame's layout, counter, on-change state, bound to its node's output
   buffer) and TxNode (a node's transmit hook). */
#include "speedups.h"

/* (the cycle collector's view of each type: pytype.h) */
static int TxFrame_traverse(TxFrame *self, visitproc visit, void *arg) {
    TB_VISIT(self->frame_id, self->dlc_obj, self->bus, self->bus_name, self->routes, self->handle, self->send);
    TB_VISIT_BUFFER(self->values, self->have_values);
    return 0;
}

static int TxFrame_clear(TxFrame *self) {
    TB_CLEAR(self->frame_id, self->dlc_obj, self->bus, self->bus_name, self->routes, self->handle, self->send);
    tb_release_buffer(&self->values, &self->have_values);
    return 0;
}

TB_GC_DEALLOC_OWNING(TxFrame, sig, src, last)

static int TxFrame_init(TxFrame *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    /* (dlc, signals, counter | None, checksum_byte | -1, crc_seed, frame_id, extended, period,
        on_change, bits, bus, bus_name[, fd[, secoc | None]]) */
    int dlc, checksum_byte, crc_seed, extended, on_change, fd = 0;
    long long period;
    double bits;
    PyObject *signals, *counter, *frame_id, *bus, *bus_name, *sec = NULL;
    if (!PyArg_ParseTuple(args, "iOOiiO!pLpdOU|pO", &dlc, &signals, &counter, &checksum_byte, &crc_seed,
                          &PyLong_Type, &frame_id, &extended, &period, &on_change, &bits, &bus, &bus_name, &fd, &sec))
        return -1;
    self->fd = fd;
    if (!configured) { PyErr_SetString(PyExc_RuntimeError, "_speedups.configure() first"); return -1; }
    if (parse_layout(&self->L, dlc, counter, checksum_byte, crc_seed) < 0) return -1;
    if (parse_secoc(&self->L, sec) < 0) return -1;
    if (parse_signals(signals, &self->sig, &self->nsig, 0, dlc) < 0) return -1;
    /* distinct sources, sorted, as network._Tx.src */
    self->src = PyMem_Calloc(self->nsig ? self->nsig : 1, sizeof(int));
    self->last = PyMem_Calloc(self->nsig ? self->nsig : 1, sizeof(double));
    if (!self->src || !self->last) { PyErr_NoMemory(); return -1; }
    self->nsrc = 0;
    for (int i = 0; i < self->nsig; i++) {
        int v = self->sig[i].src, seen = 0;
        if (v < 0) continue;
        for (int j = 0; j < self->nsrc; j++) seen |= self->src[j] == v;
        if (!seen) self->src[self->nsrc++] = v;
    }
    for (int i = 1; i < self->nsrc; i++)
        for (int j = i; j > 0 && self->src[j - 1] > self->src[j]; j--) {
            int t = self->src[j]; self->src[j] = self->src[j - 1]; self->src[j - 1] = t;
        }
    self->period = period > 0 ? period : 1;
    self->on_change = on_change;
    self->bits = bits;
    self->extended = extended;
    Py_INCREF(frame_id); self->frame_id = frame_id;
    self->dlc_obj = PyLong_FromLong(wire_of(&self->L));
    if (!PyObject_TypeCheck(bus, &BusBudgetType)) { PyErr_SetString(PyExc_TypeError, "bus must be a BusBudget"); return -1; }
    Py_INCREF(bus); self->bus = bus;
    Py_INCREF(bus_name); self->bus_name = bus_name;
    return 0;
}

/* how close to a half raw step a value counts as the half step (in raw steps): codec.TIE */
#define TB_TIE 1e-6

/* the payload from values; -1 for a non-finite value (nothing written), else the saturation flag */
static int encode_core(TxFrame *f, const double *vals, Py_ssize_t nvals, uint64_t counter, uint8_t *out) {
    int flags = 0;
    const Layout *L = &f->L;
    memset(out, 0, L->dlc);
    for (int i = 0; i < f->nsig; i++) {
        const Signal *s = &f->sig[i];
        uint64_t bits;
        if (s->src < 0) {
            bits = s->const_bits;
        } else {
            if (s->src >= nvals) return -2;
            double x = vals[s->src];
            if (s->offset != 0.0) x = x - s->offset;
            double y = x / s->scale;
            if (!isfinite(y)) return -1;
            double r = nearbyint(y), d = y - r; /* round half to even, as Python's round() */
            if (d >= 0.5 - TB_TIE || d <= TB_TIE - 0.5) {
                /* tie-safe, as codec.py: near a half step, the half step, rounded half to even */
                double lo = d > 0.0 ? r : r - 1.0;
                r = fmod(lo, 2.0) == 0.0 ? lo : lo + 1.0;
            }
            /* the clamp compares integers, as codec.py's does: a 64-bit signal's raw_max (2^63 - 1)
               is no double, and r = 2^63 must clamp, not overflow */
            long long ri;
            if (r < -0x1p63) { ri = s->raw_min; flags = 1; }
            else if (r >= 0x1p63) { ri = s->raw_max; flags = 1; }
            else {
                ri = (long long)r;
                if (ri < s->raw_min) { ri = s->raw_min; flags = 1; }
                else if (ri > s->raw_max) { ri = s->raw_max; flags = 1; }
            }
            bits = ((uint64_t)ri & s->mask) << s->at.shift;
        }
        if (bits) window_or(out, &s->at, bits);
    }
    if (L->has_counter) window_or(out, &L->counter_at, (counter & L->counter_mask) << L->counter_at.shift);
    if (L->protected_) out[L->checksum_byte] = crc_of(L, out);
    return flags;
}

static PyObject *TxFrame_encode(TxFrame *self, PyObject *args) {
    /* encode(values, counter) -> (bytearray, flags), as codec.FrameCodec.compile_encoder's */
    PyObject *values;
    long long counter;
    if (!PyArg_ParseTuple(args, "OL", &values, &counter)) return NULL;
    PyObject *seq = PySequence_Fast(values, "values must be a sequence");
    if (!seq) return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    double *v = PyMem_Malloc((n ? n : 1) * sizeof(double));
    if (!v) { Py_DECREF(seq); return PyErr_NoMemory(); }
    for (Py_ssize_t i = 0; i < n; i++) {
        v[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
        if (v[i] == -1.0 && PyErr_Occurred()) { PyMem_Free(v); Py_DECREF(seq); return NULL; }
    }
    Py_DECREF(seq);
    uint8_t out[MAX_DLC];
    int flags = encode_core(self, v, n, (uint64_t)counter, out);
    PyMem_Free(v);
    if (flags == -2) { PyErr_SetString(PyExc_IndexError, "values too short"); return NULL; }
    if (flags < 0) { PyErr_SetString(PyExc_ValueError, "cannot encode a NaN or infinite value"); return NULL; }
    PyObject *ba = PyByteArray_FromStringAndSize((const char *)out, self->L.dlc);
    if (!ba) return NULL;
    return Py_BuildValue("(Ni)", ba, flags);
}

static PyObject *TxFrame_protect(TxFrame *self, PyObject *args) {
    /* protect(payload, counter) -> bytearray: the secured frame of an authentic payload, as
       secoc.Secured.protect (for the tests) */
    Py_buffer b;
    long long counter;
    if (!PyArg_ParseTuple(args, "y*L", &b, &counter)) return NULL;
    if (!self->L.sec.on || b.len != self->L.dlc) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "protect: a secured frame's payload expected");
        return NULL;
    }
    uint8_t out[MAX_DLC];
    memcpy(out, b.buf, (size_t)b.len);
    PyBuffer_Release(&b);
    secoc_protect(&self->L, out, (uint64_t)counter);
    return PyByteArray_FromStringAndSize((const char *)out, self->L.sec.wire);
}

static PyObject *TxFrame_bind(TxFrame *self, PyObject *args) {
    /* bind(values, routes, handle, send): the output buffer (float64, contiguous), and either the
       lockstep handle's route cache and the handle, or None, None and a send callable */
    PyObject *values, *routes, *handle, *send;
    if (!PyArg_ParseTuple(args, "OOOO", &values, &routes, &handle, &send)) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(values, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) return NULL;
    if (view.itemsize != 8 || !view.format || strcmp(view.format, "d") != 0) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_TypeError, "the output buffer must be float64");
        return NULL;
    }
    if (self->have_values) PyBuffer_Release(&self->values);
    self->values = view;
    self->have_values = 1;
    Py_CLEAR(self->routes);
    Py_CLEAR(self->handle);
    Py_CLEAR(self->send);
    if (routes != Py_None) {
        if (!PyDict_Check(routes)) { PyErr_SetString(PyExc_TypeError, "routes must be a dict"); return NULL; }
        Py_INCREF(routes); self->routes = routes;
        Py_INCREF(handle); self->handle = handle;
    } else {
        Py_INCREF(send); self->send = send;
    }
    Py_RETURN_NONE;
}

static PyMemberDef TxFrame_members[] = {
    {"counter", T_LONGLONG, offsetof(TxFrame, counter), 0, "the rolling counter the next frame carries"},
    {"fv", T_LONGLONG, offsetof(TxFrame, fv), 0, "SecOC: the message counter of the next frame's freshness value"},
    {"period", T_LONGLONG, offsetof(TxFrame, period), READONLY, "steps between cyclic sends"},
    {"bits", T_DOUBLE, offsetof(TxFrame, bits), READONLY, "bits on the wire (arbitration-phase bit times)"},
    {NULL}};

static PyMethodDef TxFrame_methods[] = {
    {"encode", (PyCFunction)TxFrame_encode, METH_VARARGS, "encode(values, counter) -> (bytearray, flags)"},
    {"bind", (PyCFunction)TxFrame_bind, METH_VARARGS, "bind(values, routes, handle, send)"},
    {"protect", (PyCFunction)TxFrame_protect, METH_VARARGS, "protect(payload, counter) -> the secured frame"},
    {NULL}};

PyTypeObject TxFrameType = {
    TB_GC_TYPE(TxFrame, "A frame a CAN node sends (see the module docstring)."),
    .tp_members = TxFrame_members,
    .tp_methods = TxFrame_methods,
};

/* Put a message on the lockstep bus: append it to every queue the sending handle's route for
   its ID names (the handle computes a missing route). */
static int deliver(TxFrame *f, PyObject *msg) {
    if (f->routes == NULL) {
        if (Py_IS_TYPE(f->send, &PortSenderType)) return portsender_send(f->send, msg); /* (udp.c: no Python call) */
        PyObject *r = PyObject_CallOneArg(f->send, msg);
        if (!r) return -1;
        Py_DECREF(r);
        return 0;
    }
    PyObject *route = PyDict_GetItemWithError(f->routes, f->frame_id); /* borrowed */
    PyObject *owned = NULL;
    if (route == NULL) {
        if (PyErr_Occurred()) return -1;
        owned = route = PyObject_CallMethodOneArg(f->handle, str_route, f->frame_id);
        if (!route) return -1;
    }
    if (!PyTuple_Check(route)) { Py_XDECREF(owned); PyErr_SetString(PyExc_TypeError, "route must be a tuple"); return -1; }
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(route); i++) {
        PyObject *q = PyTuple_GET_ITEM(route, i);
        if (PyList_Append(q, msg) < 0) { Py_XDECREF(owned); return -1; }
    }
    Py_XDECREF(owned);
    return 0;
}

/* A frame's next message from vals, its counter and SecOC's freshness advanced, not delivered
   and not counted: the plant side's SYNC (sync.c).  NULL with an exception set. */
PyObject *txframe_message(PyObject *frame, const double *vals, Py_ssize_t n, PyObject *stamp, PyObject *channel) {
    if (!Py_IS_TYPE(frame, &TxFrameType)) { PyErr_SetString(PyExc_TypeError, "a TxFrame"); return NULL; }
    TxFrame *f = (TxFrame *)frame;
    uint8_t payload[MAX_DLC];
    int flags = encode_core(f, vals, n, (uint64_t)f->counter, payload);
    if (flags == -2) { PyErr_SetString(PyExc_IndexError, "values too short"); return NULL; }
    if (flags < 0) { PyErr_SetString(PyExc_ValueError, "cannot encode a NaN or infinite value"); return NULL; }
    f->counter = (f->counter + 1) & (long long)f->L.counter_mask;
    if (f->L.sec.on) secoc_protect(&f->L, payload, (uint64_t)f->fv++);
    PyObject *data = PyByteArray_FromStringAndSize((const char *)payload, wire_of(&f->L));
    if (!data) return NULL;
    return new_message(stamp, f->frame_id, f->extended, data, f->dlc_obj, channel, f->fd);
}

enum { TX_NONFINITE = 1, TX_SATURATED = 2, TX_DEFER = 3, TX_DEFER_SATURATED = 4 };

/* The frames of one node from index start, in the node's order, for emission e (frames after
   step e - 1) with timestamp stamp (s).  Sent frames are appended to list sent as
   (msg, bus name, sender).  Returns 0 when done, 1 at a frame Python must finish (*index, *code,
   *msg set: TX_NONFINITE not sent and its counter unchanged; TX_SATURATED sent; TX_DEFER made and
   counted but over this step's bit budget: Python queues it; TX_DEFER_SATURATED the same for a
   frame that saturated too), -1 on error. */
static int transmit_core(PyObject *frames, Py_ssize_t start, long long e, PyObject *stamp, PyObject *sent,
                         PyObject *sender, Py_ssize_t *index, int *code, PyObject **out_msg) {
    Py_ssize_t n = PyTuple_GET_SIZE(frames);
    *out_msg = NULL;
    for (Py_ssize_t i = start; i < n; i++) {
        TxFrame *f = (TxFrame *)PyTuple_GET_ITEM(frames, i);
        if (!Py_IS_TYPE(f, &TxFrameType) || !f->have_values) {
            PyErr_SetString(PyExc_TypeError, "transmit: bound TxFrame objects expected");
            return -1;
        }
        const double *vals = (const double *)f->values.buf;
        Py_ssize_t nvals = f->values.len / 8;
        int due;
        if (!f->on_change) {
            due = f->period == 1 || e % f->period == 0;
        } else if (e % f->period == 0) {
            due = 1;
        } else {
            due = !f->have_last;
            for (int j = 0; j < f->nsrc && !due; j++) due = vals[f->src[j]] != f->last[j];
        }
        if (!due) continue;
        if (f->on_change) {
            for (int j = 0; j < f->nsrc; j++) f->last[j] = vals[f->src[j]];
            f->have_last = 1;
        }
        uint8_t payload[MAX_DLC];
        int flags = encode_core(f, vals, nvals, (uint64_t)f->counter, payload);
        if (flags == -2) { PyErr_SetString(PyExc_IndexError, "transmit: output buffer too short"); return -1; }
        if (flags < 0) { *index = i; *code = TX_NONFINITE; return 1; }
        f->counter = (f->counter + 1) & (long long)f->L.counter_mask;
        if (f->L.sec.on) secoc_protect(&f->L, payload, (uint64_t)f->fv++);
        PyObject *data = PyByteArray_FromStringAndSize((const char *)payload, wire_of(&f->L));
        if (!data) return -1;
        PyObject *msg = new_message(stamp, f->frame_id, f->extended, data, f->dlc_obj, f->bus_name, f->fd);
        if (!msg) return -1;
        BusBudget *bus = (BusBudget *)f->bus;
        if (!budget_fits(bus, f->bits)) {
            *index = i;
            *code = flags ? TX_DEFER_SATURATED : TX_DEFER;
            *out_msg = msg;
            return 1;
        }
        bus->bits_left -= f->bits;
        if (deliver(f, msg) < 0) { Py_DECREF(msg); return -1; }
        bus->frames += 1;
        PyObject *entry = PyTuple_Pack(3, msg, f->bus_name, sender);
        Py_DECREF(msg);
        if (!entry) return -1;
        int rc = PyList_Append(sent, entry);
        Py_DECREF(entry);
        if (rc < 0) return -1;
        if (flags) { *index = i; *code = TX_SATURATED; return 1; }
    }
    return 0;
}

/* TxNode: a node's transmit hook.  node(t_ns) after the step that started at t_ns sends what is
   due (emission e = (t - t0) / h + 1, timestamp t0 + e h); emit(e) for an explicit emission.
   What C cannot finish goes to on_anomaly(index, code, msg | None); nothing is sent while
   silenced.  The node of a component stepping every `every` master steps from step `phase`
   counts its frames' periods in its own steps, as CanNode._send_due: emission e is its own
   emission (e - 1 - phase) / every + 1 (0 at e = 0). */

/* (cleared: no frames, emit raises) */
TB_GC_HOLDS(TxNode, frames, sent, sender, on_anomaly)
TB_GC_DEALLOC(TxNode)

static int TxNode_init(TxNode *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    /* TxNode(frames, sent, sender, t0_ns, h_ns, on_anomaly[, every, phase]) */
    PyObject *frames, *sent, *sender, *cb;
    self->every = 1;
    self->phase = 0;
    if (!PyArg_ParseTuple(args, "O!O!OLLO|LL", &PyTuple_Type, &frames, &PyList_Type, &sent, &sender, &self->t0,
                          &self->h, &cb, &self->every, &self->phase))
        return -1;
    if (self->h <= 0) { PyErr_SetString(PyExc_ValueError, "h must be positive"); return -1; }
    if (self->every < 1 || self->phase < 0 || self->phase >= self->every) {
        PyErr_SetString(PyExc_ValueError, "every must be >= 1 and 0 <= phase < every");
        return -1;
    }
    Py_XSETREF(self->frames, Py_NewRef(frames));
    Py_XSETREF(self->sent, Py_NewRef(sent));
    Py_XSETREF(self->sender, Py_NewRef(sender));
    Py_XSETREF(self->on_anomaly, Py_NewRef(cb));
    return 0;
}

PyObject *txnode_emit(TxNode *self, long long e) {
    if (self->silenced) Py_RETURN_NONE;
    if (!self->frames) { PyErr_SetString(PyExc_RuntimeError, "TxNode: not initialised or cleared"); return NULL; }
    long long own = self->every == 1 && self->phase == 0 ? e : e == 0 ? 0 : floor_div(e - 1 - self->phase, self->every) + 1;
    PyObject *stamp = PyFloat_FromDouble((double)(self->t0 + e * self->h) * 1e-9);
    if (!stamp) return NULL;
    Py_ssize_t start = 0, index;
    int code;
    PyObject *msg;
    for (;;) {
        int rc = transmit_core(self->frames, start, own, stamp, self->sent, self->sender, &index, &code, &msg);
        if (rc <= 0) {
            Py_DECREF(stamp);
            if (rc < 0) return NULL;
            Py_RETURN_NONE;
        }
        PyObject *r = PyObject_CallFunction(self->on_anomaly, "niO", index, code, msg ? msg : Py_None);
        Py_XDECREF(msg);
        if (!r) { Py_DECREF(stamp); return NULL; }
        Py_DECREF(r);
        start = index + 1;
    }
}

static PyObject *TxNode_call(TxNode *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    long long t;
    if (!PyArg_ParseTuple(args, "L", &t)) return NULL;
    return txnode_emit(self, floor_div(t - self->t0, self->h) + 1);
}

static PyObject *TxNode_emit(TxNode *self, PyObject *args) {
    long long e;
    if (!PyArg_ParseTuple(args, "L", &e)) return NULL;
    return txnode_emit(self, e);
}

static PyMemberDef TxNode_members[] = {
    {"silenced", T_INT, offsetof(TxNode, silenced), 0, "a fault keeps the node quiet"},
    {NULL}};

static PyMethodDef TxNode_methods[] = {
    {"emit", (PyCFunction)TxNode_emit, METH_VARARGS, "emit(e): send what is due at emission e"},
    {NULL}};

PyTypeObject TxNodeType = {
    TB_GC_TYPE(TxNode, "TxNode(frames, sent, sender, t0_ns, h_ns, on_anomaly[, every, phase]): node(t_ns) sends what is due."),
    .tp_call = (ternaryfunc)TxNode_call,
    .tp_members = TxNode_members,
    .tp_methods = TxNode_methods,
};
