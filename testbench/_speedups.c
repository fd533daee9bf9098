/* testbench._speedups: the per-step hot paths of a run, in C.

Each function here has a Python twin that stays the reference (testbench/can/network.py,
codec.py, mcapwrite.py, log.py, components/fmu.py); tests/test_speedups.py checks that the two give
the same bytes, and TESTBENCH_PURE_PYTHON=1 runs the twins instead.  What lives here:

  BusBudget     the base of a network bus: its bit budget per step and counts
  TxFrame       a frame a CAN node sends: its layout from the DBC, counter, on-change state
  TxNode        a node's transmit hook: encodes its due frames straight from its output buffer,
                makes the python-can Messages and puts them on the lockstep bus (or calls the
                handle's send)
  RxFrame       a frame a node receives: decode, end-to-end checks, write into the input buffer
  RxNode        a node's receive hook: drains its handles through its RxFrames, then the watchdog
  format_frames the /can/frames JSON of a batch of frames
  pack_messages MCAP Message records appended to a chunk buffer, with the message index
  snapshot,     the per-step JSON topics (joint states, FMU I/O, named signals) batched: a step's
  RowBatch      values copied into a row, orjson's text of the rows cut into messages by templates
                (RowTemplate, RowCells), written straight into the chunk by pack_messages
  FmiStepper    set inputs, do step, get outputs of an FMU in one call (FMI 2 and 3), the other
                port types' calls too
  StepPlan      one master step: each due component's receive, input copies, step, transmit
  RateWatch     the joints whose tracking-error rate v - v_target changed sign (the oscillation
                monitor's per-sample test, testbench/monitors.py)
  TrackingErrors the tracking monitor's per-sample arithmetic (testbench/metrics.py)
  exp_square    the exp-square trajectory's outputs (testbench/components/trajectory.py)

Anything unusual (a non-finite or saturated value, a spent bit budget, an unknown ID, a bad DLC,
checksum or counter) is handed back to the Python code, which does what it always did.  Times are
integer nanoseconds except python-can timestamps (seconds, as python-can has them).
*/
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>
#include <signal.h>
#include <unistd.h>

static uint8_t crc_table[256];
static int configured = 0;
static PyTypeObject *message_type = NULL;
/* offsets of can.Message's slots */
enum { M_TIMESTAMP, M_ID, M_EXT, M_REMOTE, M_ERROR, M_CHANNEL, M_DLC, M_DATA, M_FD, M_RX, M_BRS, M_ESI, M_N };
static const char *message_slots[M_N] = {"timestamp", "arbitration_id", "is_extended_id", "is_remote_frame",
                                         "is_error_frame", "channel", "dlc", "data", "is_fd", "is_rx",
                                         "bitrate_switch", "error_state_indicator"};
static Py_ssize_t slot_offset[M_N];
static PyObject *str_bits_left, *str_frames, *str_route;

#define SLOT(obj, k) (*(PyObject **)((char *)(obj) + slot_offset[k]))

static PyObject *configure(PyObject *self, PyObject *args) {
    PyObject *table, *mtype;
    if (!PyArg_ParseTuple(args, "OO!", &table, &PyType_Type, &mtype)) return NULL;
    PyObject *seq = PySequence_Fast(table, "CRC table must be a sequence");
    if (!seq) return NULL;
    if (PySequence_Fast_GET_SIZE(seq) != 256) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "CRC table must have 256 entries");
        return NULL;
    }
    for (int i = 0; i < 256; i++) {
        long v = PyLong_AsLong(PySequence_Fast_GET_ITEM(seq, i));
        if (v == -1 && PyErr_Occurred()) { Py_DECREF(seq); return NULL; }
        crc_table[i] = (uint8_t)v;
    }
    Py_DECREF(seq);
    for (int k = 0; k < M_N; k++) {
        PyObject *d = PyObject_GetAttrString(mtype, message_slots[k]);
        if (!d) return NULL;
        if (!Py_IS_TYPE(d, &PyMemberDescr_Type)) {
            Py_DECREF(d);
            PyErr_Format(PyExc_TypeError, "can.Message.%s is not a slot", message_slots[k]);
            return NULL;
        }
        PyMemberDef *m = ((PyMemberDescrObject *)d)->d_member;
        if (m->type != T_OBJECT_EX) {
            Py_DECREF(d);
            PyErr_Format(PyExc_TypeError, "can.Message.%s: unexpected slot type", message_slots[k]);
            return NULL;
        }
        slot_offset[k] = m->offset;
        Py_DECREF(d);
    }
    Py_XDECREF(message_type);
    Py_INCREF(mtype);
    message_type = (PyTypeObject *)mtype;
    configured = 1;
    Py_RETURN_NONE;
}

static inline void set_slot(PyObject *obj, int k, PyObject *value) {
    PyObject **p = (PyObject **)((char *)obj + slot_offset[k]);
    PyObject *old = *p;
    Py_INCREF(value);
    *p = value;
    Py_XDECREF(old);
}

/* A can.Message as Message(timestamp=, arbitration_id=, is_extended_id=, data=, dlc=, channel=,
   is_rx=False, is_fd=fd, bitrate_switch=fd) makes it (steals data). */
static PyObject *new_message(PyObject *stamp, PyObject *ident, int extended, PyObject *data, PyObject *dlc,
                             PyObject *channel, int fd) {
    PyObject *m = message_type->tp_alloc(message_type, 0);
    if (!m) { Py_DECREF(data); return NULL; }
    set_slot(m, M_TIMESTAMP, stamp);
    set_slot(m, M_ID, ident);
    set_slot(m, M_EXT, extended ? Py_True : Py_False);
    set_slot(m, M_REMOTE, Py_False);
    set_slot(m, M_ERROR, Py_False);
    set_slot(m, M_CHANNEL, channel);
    set_slot(m, M_DLC, dlc);
    SLOT(m, M_DATA) = data; /* stolen */
    set_slot(m, M_FD, fd ? Py_True : Py_False);
    set_slot(m, M_RX, Py_False);
    set_slot(m, M_BRS, fd ? Py_True : Py_False); /* an FD frame switches to the data bit rate */
    set_slot(m, M_ESI, Py_False);
    return m;
}

static PyObject *make_message(PyObject *self, PyObject *args) {
    /* (timestamp, arbitration_id, is_extended_id, data, dlc, channel[, is_fd]): for the tests */
    PyObject *stamp, *ident, *data, *dlc, *channel;
    int ext, fd = 0;
    if (!configured) { PyErr_SetString(PyExc_RuntimeError, "_speedups.configure() first"); return NULL; }
    if (!PyArg_ParseTuple(args, "OOpOOO|p", &stamp, &ident, &ext, &data, &dlc, &channel, &fd)) return NULL;
    PyObject *ba = PyByteArray_FromObject(data);
    if (!ba) return NULL;
    return new_message(stamp, ident, ext, ba, dlc, channel, fd);
}

/* ---------------------------------------------------------------------------------------------
   Layouts.  codec.py reads the payload (classic CAN's 8 bytes or CAN FD's 64) as one integer,
   little-endian for Intel signals and big-endian for Motorola ones, a signal at its shift in it.
   Here each signal (of at most 53 bits) is read and written through a window of at most 8 bytes
   of the payload that holds it, as one 64-bit word in the signal's byte order: the same bits.
   A frame of at most 8 bytes is one window, the whole payload. */
#define MAX_DLC 64

typedef struct {
    int byte, width, shift;  /* the window: bytes [byte, byte + width); the bits at shift in its word */
    int big_endian;
} Place;

/* where the bits [shift, shift + length) of the dlc-byte payload read as one integer (big-endian
   if big_endian) lie: the window of min(8, dlc) bytes that starts (little-endian) or ends
   (big-endian) at the byte of the lowest bit; -1 if they are not within the payload */
static int place(Place *p, int dlc, int shift, int length, int big_endian) {
    if (shift < 0 || length < 1 || length > 64 || shift + length > 8 * dlc) return -1;
    int width = dlc < 8 ? dlc : 8;
    p->width = width;
    p->big_endian = big_endian;
    if (!big_endian) {
        int b = shift / 8;
        if (b > dlc - width) b = dlc - width;
        p->byte = b;
        p->shift = shift - 8 * b;
    } else {  /* bit i of the big-endian integer is in byte dlc - 1 - i / 8 */
        int end = dlc - shift / 8;  /* one past the byte of the lowest bit */
        if (end < width) end = width;
        p->byte = end - width;
        p->shift = shift - 8 * (dlc - end);
    }
    return p->shift + length <= 64 ? 0 : -1;
}

static inline uint64_t window_get(const uint8_t *d, const Place *p) {
    uint64_t w = 0;
    if (p->big_endian)
        for (int i = 0; i < p->width; i++) w = (w << 8) | d[p->byte + i];
    else
        for (int i = p->width - 1; i >= 0; i--) w = (w << 8) | d[p->byte + i];
    return w;
}

static inline void window_or(uint8_t *d, const Place *p, uint64_t bits) {
    if (p->big_endian)
        for (int i = p->width - 1; i >= 0; i--, bits >>= 8) d[p->byte + i] |= (uint8_t)bits;
    else
        for (int i = 0; i < p->width; i++, bits >>= 8) d[p->byte + i] |= (uint8_t)bits;
}

typedef struct {
    int src;  /* TxFrame: index into the output buffer, -1: a constant; RxFrame: index into inputs */
    int shift, length, big_endian, is_signed;
    Place at;
    uint64_t mask;
    double scale, offset;
    long long raw_min, raw_max;  /* TxFrame */
    uint64_t const_bits;         /* TxFrame constant, already shifted within its window */
    int mode;                    /* RxFrame: 0 raw, 1 raw / divisor, 2 raw * scale */
    double divisor;
    int has_range;
    double minimum, maximum;
} Signal;

typedef struct {
    int dlc;
    int has_counter, counter_shift, counter_be;
    Place counter_at;
    uint64_t counter_mask;
    int protected_, checksum_byte;
    int crc_seed;
} Layout;

static int parse_layout(Layout *L, int dlc, PyObject *counter, int checksum_byte, int crc_seed) {
    if (dlc < 0 || dlc > MAX_DLC) { PyErr_SetString(PyExc_ValueError, "only frames of at most 64 bytes"); return -1; }
    L->dlc = dlc;
    L->has_counter = 0;
    L->counter_mask = 0;
    if (counter != Py_None) {
        int len;
        if (!PyArg_ParseTuple(counter, "iip", &L->counter_shift, &len, &L->counter_be)) return -1;
        if (len < 1 || len > 32) { PyErr_SetString(PyExc_ValueError, "counter length"); return -1; }
        if (place(&L->counter_at, dlc, L->counter_shift, len, L->counter_be) < 0) {
            PyErr_SetString(PyExc_ValueError, "counter outside the payload");
            return -1;
        }
        L->has_counter = 1;
        L->counter_mask = (1ull << len) - 1;
    }
    L->protected_ = checksum_byte >= 0;
    L->checksum_byte = checksum_byte;
    if (L->protected_ && checksum_byte >= dlc) { PyErr_SetString(PyExc_ValueError, "checksum byte"); return -1; }
    L->crc_seed = crc_seed;
    return 0;
}

static inline uint8_t crc_of(const Layout *L, const uint8_t *d) {
    uint8_t c = (uint8_t)L->crc_seed;
    for (int i = 0; i < L->dlc; i++)
        if (i != L->checksum_byte) c = crc_table[c ^ d[i]];
    return c ^ 0xFF;
}

/* ---------------------------------------------------------------------------------------------
   BusBudget: the base of network._Bus, so that C reads and spends the bit budget directly. */
typedef struct {
    PyObject_HEAD
    double bits_per_step, bits_left, bits_total, bits_max;
    long long steps, frames;
} BusBudget;

static PyMemberDef BusBudget_members[] = {
    {"bits_per_step", T_DOUBLE, offsetof(BusBudget, bits_per_step), 0, "bits the bus carries a step"},
    {"bits_left", T_DOUBLE, offsetof(BusBudget, bits_left), 0, "bits left in this step"},
    {"bits_total", T_DOUBLE, offsetof(BusBudget, bits_total), 0, "bits carried in the closed steps"},
    {"bits_max", T_DOUBLE, offsetof(BusBudget, bits_max), 0, "most bits carried in one step"},
    {"steps", T_LONGLONG, offsetof(BusBudget, steps), 0, "steps closed"},
    {"frames", T_LONGLONG, offsetof(BusBudget, frames), 0, "frames put on the bus"},
    {NULL}};

static PyTypeObject BusBudgetType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.BusBudget",
    .tp_basicsize = sizeof(BusBudget),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "A bus's bit budget and counts (the base of testbench.can.network._Bus).",
    .tp_new = PyType_GenericNew,
    .tp_members = BusBudget_members,
};

static PyObject *close_budgets(PyObject *self, PyObject *buses) {
    /* close_budgets(buses): the step's accounting, as CanNetwork.begin_step does it */
    if (!PyTuple_Check(buses)) { PyErr_SetString(PyExc_TypeError, "a tuple of buses"); return NULL; }
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(buses); i++) {
        PyObject *o = PyTuple_GET_ITEM(buses, i);
        if (!PyObject_TypeCheck(o, &BusBudgetType)) { PyErr_SetString(PyExc_TypeError, "BusBudget expected"); return NULL; }
        BusBudget *b = (BusBudget *)o;
        double used = b->bits_per_step - b->bits_left;
        b->bits_total += used;
        b->steps += 1;
        if (used > b->bits_max) b->bits_max = used;
        b->bits_left = b->bits_per_step;
    }
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------------------------------------
   TxFrame */
typedef struct {
    PyObject_HEAD
    Layout L;
    int nsig;
    Signal *sig;
    int nsrc;
    int *src;        /* the distinct source indices, for on-change */
    double *last;    /* their values when last sent */
    int have_last;
    long long counter;
    long long period;
    int on_change;
    double bits;         /* on the wire, the data phase's at its bit rate (fractional for CAN FD) */
    int extended, fd;    /* fd: a CAN FD frame, sent with the data phase's bit rate */
    PyObject *frame_id;  /* int */
    PyObject *dlc_obj;   /* int */
    PyObject *bus;       /* the network's _Bus: bits_left, frames */
    PyObject *bus_name;  /* str: Message.channel and the frames entry */
    PyObject *routes;    /* lockstep: the sending handle's {id: (queue, ...)} cache, or NULL */
    PyObject *handle;    /* lockstep: the sending handle (its _route fills the cache) */
    PyObject *send;      /* other interfaces: the handle's send */
    Py_buffer values;    /* the component's output buffer */
    int have_values;
} TxFrame;

static int parse_signals(PyObject *signals, Signal **out, int *n, int rx, int dlc) {
    PyObject *seq = PySequence_Fast(signals, "signals must be a sequence");
    if (!seq) return -1;
    Py_ssize_t count = PySequence_Fast_GET_SIZE(seq);
    Signal *s = PyMem_Calloc(count ? count : 1, sizeof(Signal));
    if (!s) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < count; i++) {
        PyObject *t = PySequence_Fast_GET_ITEM(seq, i);
        Signal *g = &s[i];
        int ok;
        if (rx)  /* (dst, shift, length, signed, mode, divisor, scale, offset, has_range, min, max, big_endian) */
            ok = PyArg_ParseTuple(t, "iiipidddpddp", &g->src, &g->shift, &g->length, &g->is_signed, &g->mode,
                                  &g->divisor, &g->scale, &g->offset, &g->has_range, &g->minimum, &g->maximum,
                                  &g->big_endian);
        else     /* (src, shift, length, signed, scale, offset, raw_min, raw_max, big_endian) */
            ok = PyArg_ParseTuple(t, "iiipddLLp", &g->src, &g->shift, &g->length, &g->is_signed, &g->scale,
                                  &g->offset, &g->raw_min, &g->raw_max, &g->big_endian);
        if (!ok) { PyMem_Free(s); Py_DECREF(seq); return -1; }
        if (g->length < 1 || g->length > 53 || place(&g->at, dlc, g->shift, g->length, g->big_endian) < 0) {
            PyMem_Free(s);
            Py_DECREF(seq);
            PyErr_SetString(PyExc_ValueError, "only signals of 1 to 53 bits within the payload");
            return -1;
        }
        g->mask = (1ull << g->length) - 1;
        if (!rx && g->src < 0) {
            long long c = 0;
            if (c < g->raw_min) c = g->raw_min;
            if (c > g->raw_max) c = g->raw_max;
            g->const_bits = ((uint64_t)c & g->mask) << g->at.shift;
        }
    }
    Py_DECREF(seq);
    *out = s;
    *n = (int)count;
    return 0;
}

/* The cycle collector's view (every GC type below does the same): traverse visits each object
   held, a bound buffer's exporter included; clear drops them, leaving the object inert (its calls
   raise or do nothing), as the collector may clear one member of a cycle before the others. */
static int TxFrame_traverse(TxFrame *self, visitproc visit, void *arg) {
    Py_VISIT(self->frame_id);
    Py_VISIT(self->dlc_obj);
    Py_VISIT(self->bus);
    Py_VISIT(self->bus_name);
    Py_VISIT(self->routes);
    Py_VISIT(self->handle);
    Py_VISIT(self->send);
    if (self->have_values) Py_VISIT(self->values.obj);
    return 0;
}

static int TxFrame_clear(TxFrame *self) {
    Py_CLEAR(self->frame_id);
    Py_CLEAR(self->dlc_obj);
    Py_CLEAR(self->bus);
    Py_CLEAR(self->bus_name);
    Py_CLEAR(self->routes);
    Py_CLEAR(self->handle);
    Py_CLEAR(self->send);
    if (self->have_values) PyBuffer_Release(&self->values);
    self->have_values = 0;
    return 0;
}

static void TxFrame_dealloc(TxFrame *self) {
    PyObject_GC_UnTrack(self);
    TxFrame_clear(self);
    PyMem_Free(self->sig);
    PyMem_Free(self->src);
    PyMem_Free(self->last);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int TxFrame_init(TxFrame *self, PyObject *args, PyObject *kw) {
    /* (dlc, signals, counter | None, checksum_byte | -1, crc_seed, frame_id, extended, period,
        on_change, bits, bus, bus_name[, fd]) */
    int dlc, checksum_byte, crc_seed, extended, on_change, fd = 0;
    long long period;
    double bits;
    PyObject *signals, *counter, *frame_id, *bus, *bus_name;
    if (!PyArg_ParseTuple(args, "iOOiiO!pLpdOU|p", &dlc, &signals, &counter, &checksum_byte, &crc_seed,
                          &PyLong_Type, &frame_id, &extended, &period, &on_change, &bits, &bus, &bus_name, &fd))
        return -1;
    self->fd = fd;
    if (!configured) { PyErr_SetString(PyExc_RuntimeError, "_speedups.configure() first"); return -1; }
    if (parse_layout(&self->L, dlc, counter, checksum_byte, crc_seed) < 0) return -1;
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
    self->dlc_obj = PyLong_FromLong(dlc);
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
            long long ri;
            if (r < (double)s->raw_min) { ri = s->raw_min; flags = 1; }
            else if (r > (double)s->raw_max) { ri = s->raw_max; flags = 1; }
            else ri = (long long)r;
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
    {"period", T_LONGLONG, offsetof(TxFrame, period), READONLY, "steps between cyclic sends"},
    {"bits", T_DOUBLE, offsetof(TxFrame, bits), READONLY, "bits on the wire (arbitration-phase bit times)"},
    {NULL}};

static PyMethodDef TxFrame_methods[] = {
    {"encode", (PyCFunction)TxFrame_encode, METH_VARARGS, "encode(values, counter) -> (bytearray, flags)"},
    {"bind", (PyCFunction)TxFrame_bind, METH_VARARGS, "bind(values, routes, handle, send)"},
    {NULL}};

static PyTypeObject TxFrameType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.TxFrame",
    .tp_basicsize = sizeof(TxFrame),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)TxFrame_traverse,
    .tp_clear = (inquiry)TxFrame_clear,
    .tp_doc = "A frame a CAN node sends (see the module docstring).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)TxFrame_init,
    .tp_dealloc = (destructor)TxFrame_dealloc,
    .tp_members = TxFrame_members,
    .tp_methods = TxFrame_methods,
};

/* Put a message on the lockstep bus: append it to every queue the sending handle's route for
   its ID names (the handle computes a missing route). */
static int deliver(TxFrame *f, PyObject *msg) {
    if (f->routes == NULL) {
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
        PyObject *data = PyByteArray_FromStringAndSize((const char *)payload, f->L.dlc);
        if (!data) return -1;
        PyObject *msg = new_message(stamp, f->frame_id, f->extended, data, f->dlc_obj, f->bus_name, f->fd);
        if (!msg) return -1;
        BusBudget *bus = (BusBudget *)f->bus;
        if (!(bus->bits_left >= f->bits)) {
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
typedef struct {
    PyObject_HEAD
    PyObject *frames, *sent, *sender, *on_anomaly;
    long long t0, h, every, phase;
    int silenced;
} TxNode;

static int TxNode_traverse(TxNode *self, visitproc visit, void *arg) {
    Py_VISIT(self->frames);
    Py_VISIT(self->sent);
    Py_VISIT(self->sender);
    Py_VISIT(self->on_anomaly);
    return 0;
}

static int TxNode_clear(TxNode *self) {
    Py_CLEAR(self->frames);
    Py_CLEAR(self->sent);
    Py_CLEAR(self->sender);
    Py_CLEAR(self->on_anomaly);
    return 0;
}

static void TxNode_dealloc(TxNode *self) {
    PyObject_GC_UnTrack(self);
    TxNode_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int TxNode_init(TxNode *self, PyObject *args, PyObject *kw) {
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

static inline long long floor_div(long long a, long long b) {
    long long q = a / b;
    return (a % b != 0 && (a < 0) != (b < 0)) ? q - 1 : q;
}

static PyObject *txnode_emit(TxNode *self, long long e) {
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

static PyTypeObject TxNodeType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.TxNode",
    .tp_basicsize = sizeof(TxNode),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)TxNode_traverse,
    .tp_clear = (inquiry)TxNode_clear,
    .tp_doc = "TxNode(frames, sent, sender, t0_ns, h_ns, on_anomaly[, every, phase]): node(t_ns) sends what is due.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)TxNode_init,
    .tp_dealloc = (destructor)TxNode_dealloc,
    .tp_call = (ternaryfunc)TxNode_call,
    .tp_members = TxNode_members,
    .tp_methods = TxNode_methods,
};

/* ---------------------------------------------------------------------------------------------
   RxFrame */
typedef struct {
    PyObject_HEAD
    Layout L;
    int nsig;
    Signal *sig;
    long long last_counter, lost, last_valid, received;
    Py_buffer inputs;
    int have_inputs;
} RxFrame;

static int RxFrame_traverse(RxFrame *self, visitproc visit, void *arg) {
    if (self->have_inputs) Py_VISIT(self->inputs.obj);
    return 0;
}

static int RxFrame_clear(RxFrame *self) {
    if (self->have_inputs) PyBuffer_Release(&self->inputs);
    self->have_inputs = 0;
    return 0;
}

static void RxFrame_dealloc(RxFrame *self) {
    PyObject_GC_UnTrack(self);
    RxFrame_clear(self);
    PyMem_Free(self->sig);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int RxFrame_init(RxFrame *self, PyObject *args, PyObject *kw) {
    /* (dlc, signals, counter | None, checksum_byte | -1, crc_seed, inputs) */
    int dlc, checksum_byte, crc_seed;
    PyObject *signals, *counter, *inputs;
    if (!PyArg_ParseTuple(args, "iOOiiO", &dlc, &signals, &counter, &checksum_byte, &crc_seed, &inputs)) return -1;
    if (!configured) { PyErr_SetString(PyExc_RuntimeError, "_speedups.configure() first"); return -1; }
    if (parse_layout(&self->L, dlc, counter, checksum_byte, crc_seed) < 0) return -1;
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
static inline double signal_value(const Signal *s, const uint8_t *d) {
    uint64_t raw = (window_get(d, &s->at) >> s->at.shift) & s->mask;
    long long v = (long long)raw;
    if (s->is_signed && (raw >> (s->length - 1)) & 1) v -= (long long)(1ull << s->length);
    double y = s->mode == 0 ? (double)v : s->mode == 1 ? (double)v / s->divisor : (double)v * s->scale;
    if (s->offset != 0.0) y = y + s->offset;
    return y;
}

/* 0 ok (values written), 1 bad checksum, 2 repeated counter, 3 out of range, as
   codec.FrameCodec.compile_receiver's accept */
static int accept_core(RxFrame *r, const uint8_t *d) { /* d: the frame's dlc bytes */
    const Layout *L = &r->L;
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

static PyObject *RxFrame_accept(RxFrame *self, PyObject *arg) {
    Py_buffer b;
    if (PyObject_GetBuffer(arg, &b, PyBUF_SIMPLE) < 0) return NULL;
    if (b.len != self->L.dlc) {
        PyBuffer_Release(&b);
        PyErr_Format(PyExc_ValueError, "accept: %zd bytes, the frame has %d", b.len, self->L.dlc);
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
    {NULL}};

/* A frame's row for /can/signals (viz/topics.py): [t (s), counter, ...] with each signal's
   physical value at its destination column (within width); no end-to-end state is touched.
   Returns t_ns, -1 for a frame failing its checksum, -2 for one this cannot read (not a
   python-can Message of the frame's length: the caller decodes it), -3 for a destination
   outside the row. */
static long long decode_row_core(RxFrame *self, PyObject *msg, double *out, Py_ssize_t width) {
    if (!Py_IS_TYPE(msg, message_type)) return -2;
    PyObject *data = SLOT(msg, M_DATA), *ts = SLOT(msg, M_TIMESTAMP);
    if (!data || !ts || !PyFloat_CheckExact(ts)) return -2;
    Py_ssize_t len;
    const uint8_t *d = payload_of(data, &len);
    if (!d || len != self->L.dlc) return -2;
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

static int block_rows(PyObject *block, Py_buffer *b, const char *who) {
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

static PyTypeObject RxFrameType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.RxFrame",
    .tp_basicsize = sizeof(RxFrame),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)RxFrame_traverse,
    .tp_clear = (inquiry)RxFrame_clear,
    .tp_doc = "A frame a CAN node receives (see the module docstring).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RxFrame_init,
    .tp_dealloc = (destructor)RxFrame_dealloc,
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
        if (!d || len != f->L.dlc) return 1;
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
typedef struct {
    PyObject_HEAD
    PyObject *sources, *rx, *on_anomaly, *on_watchdog;
    long long t0, h, deadline;
    int watchdog, tripped;
} RxNode;

static int RxNode_traverse(RxNode *self, visitproc visit, void *arg) {
    Py_VISIT(self->sources);
    Py_VISIT(self->rx);
    Py_VISIT(self->on_anomaly);
    Py_VISIT(self->on_watchdog);
    return 0;
}

static int RxNode_clear(RxNode *self) {
    Py_CLEAR(self->sources);
    Py_CLEAR(self->rx);
    Py_CLEAR(self->on_anomaly);
    Py_CLEAR(self->on_watchdog);
    return 0;
}

static void RxNode_dealloc(RxNode *self) {
    PyObject_GC_UnTrack(self);
    RxNode_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int RxNode_init(RxNode *self, PyObject *args, PyObject *kw) {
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

static PyObject *rxnode_receive(RxNode *self, long long t);

static PyObject *RxNode_call(RxNode *self, PyObject *args, PyObject *kw) {
    long long t;
    if (!PyArg_ParseTuple(args, "L", &t)) return NULL;
    return rxnode_receive(self, t);
}

static PyObject *rxnode_receive(RxNode *self, long long t) {
    if (!self->sources) { PyErr_SetString(PyExc_RuntimeError, "RxNode: not initialised or cleared"); return NULL; }
    long long k = floor_div(t - self->t0, self->h);
    for (Py_ssize_t s = 0; s < PyTuple_GET_SIZE(self->sources); s++) {
        PyObject *src = PyTuple_GET_ITEM(self->sources, s), *msgs;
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

static PyTypeObject RxNodeType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.RxNode",
    .tp_basicsize = sizeof(RxNode),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)RxNode_traverse,
    .tp_clear = (inquiry)RxNode_clear,
    .tp_doc = "RxNode(sources, rx, t0_ns, h_ns, on_anomaly, watchdog, on_watchdog): node(t_ns) receives.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RxNode_init,
    .tp_dealloc = (destructor)RxNode_dealloc,
    .tp_call = (ternaryfunc)RxNode_call,
    .tp_members = RxNode_members,
};

/* ---------------------------------------------------------------------------------------------
   Logging */
static const char hexdigits[] = "0123456789abcdef";

static int seconds_text(char *out, long long t_ns) {
    /* exact decimal seconds of integer ns, as log._seconds */
    unsigned long long a = t_ns < 0 ? (unsigned long long)(-(t_ns + 1)) + 1 : (unsigned long long)t_ns;
    return sprintf(out, "%s%llu.%09llu", t_ns < 0 ? "-" : "", a / 1000000000ull, a % 1000000000ull);
}

static PyObject *quoted_of(PyObject *cache, PyObject *quote, PyObject *s) {
    PyObject *q = PyDict_GetItemWithError(cache, s); /* borrowed */
    if (q) return q;
    if (PyErr_Occurred()) return NULL;
    q = PyObject_CallOneArg(quote, s);
    if (!q) return NULL;
    if (!PyBytes_Check(q)) { Py_DECREF(q); PyErr_SetString(PyExc_TypeError, "quote must return bytes"); return NULL; }
    int rc = PyDict_SetItem(cache, s, q);
    Py_DECREF(q);
    return rc < 0 ? NULL : q; /* the cache holds it */
}

static PyObject *format_frames(PyObject *self, PyObject *args) {
    /* format_frames(frames, cache, quote) -> [(t_ns, json bytes), ...]
       frames: (msg, bus name, sender) as the network records them; each becomes the /can/frames
       message {"t":..,"bus":..,"id":..,"dlc":..,"data":"hex","sender":..} with t exact to the ns.
       quote(str) -> the JSON text of a name (bytes), kept in dict cache. */
    PyObject *frames, *cache, *quote;
    if (!PyArg_ParseTuple(args, "O!O!O", &PyList_Type, &frames, &PyDict_Type, &cache, &quote)) return NULL;
    Py_ssize_t n = PyList_GET_SIZE(frames);
    PyObject *out = PyList_New(n);
    if (!out) return NULL;
    char buf[1024];
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *entry = PyList_GET_ITEM(frames, i);
        if (!PyTuple_Check(entry) || PyTuple_GET_SIZE(entry) != 3) goto bad;
        PyObject *msg = PyTuple_GET_ITEM(entry, 0);
        PyObject *bus = quoted_of(cache, quote, PyTuple_GET_ITEM(entry, 1));
        if (!bus) goto fail;
        PyObject *sender = quoted_of(cache, quote, PyTuple_GET_ITEM(entry, 2));
        if (!sender) goto fail;
        int fast = Py_IS_TYPE(msg, message_type);
        PyObject *ts = fast ? SLOT(msg, M_TIMESTAMP) : PyObject_GetAttrString(msg, "timestamp");
        PyObject *ido = fast ? SLOT(msg, M_ID) : PyObject_GetAttrString(msg, "arbitration_id");
        PyObject *dlco = fast ? SLOT(msg, M_DLC) : PyObject_GetAttrString(msg, "dlc");
        PyObject *data = fast ? SLOT(msg, M_DATA) : PyObject_GetAttrString(msg, "data");
        if (fast) { Py_XINCREF(ts); Py_XINCREF(ido); Py_XINCREF(dlco); Py_XINCREF(data); }
        if (!ts || !ido || !dlco || !data) {
            Py_XDECREF(ts); Py_XDECREF(ido); Py_XDECREF(dlco); Py_XDECREF(data);
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_AttributeError, "incomplete can.Message");
            goto fail;
        }
        double stamp = PyFloat_AsDouble(ts);
        long long ident = PyLong_AsLongLong(ido);
        long long dlc = PyLong_AsLongLong(dlco);
        Py_DECREF(ts); Py_DECREF(ido); Py_DECREF(dlco);
        if (PyErr_Occurred()) { Py_DECREF(data); goto fail; }
        long long t_ns = (long long)nearbyint(stamp * 1e9); /* round(), half to even */
        Py_buffer b;
        if (PyObject_GetBuffer(data, &b, PyBUF_SIMPLE) < 0) { Py_DECREF(data); goto fail; }
        Py_DECREF(data);
        Py_ssize_t need = 160 + PyBytes_GET_SIZE(bus) + PyBytes_GET_SIZE(sender) + 2 * b.len;
        char *p = need <= (Py_ssize_t)sizeof(buf) ? buf : PyMem_Malloc(need);
        if (!p) { PyBuffer_Release(&b); PyErr_NoMemory(); goto fail; }
        char *w = p;
        memcpy(w, "{\"t\":", 5); w += 5;
        w += seconds_text(w, t_ns);
        memcpy(w, ",\"bus\":", 7); w += 7;
        memcpy(w, PyBytes_AS_STRING(bus), PyBytes_GET_SIZE(bus)); w += PyBytes_GET_SIZE(bus);
        w += sprintf(w, ",\"id\":%lld,\"dlc\":%lld,\"data\":\"", ident, dlc);
        const uint8_t *d = b.buf;
        for (Py_ssize_t j = 0; j < b.len; j++) { *w++ = hexdigits[d[j] >> 4]; *w++ = hexdigits[d[j] & 15]; }
        PyBuffer_Release(&b);
        memcpy(w, "\",\"sender\":", 11); w += 11;
        memcpy(w, PyBytes_AS_STRING(sender), PyBytes_GET_SIZE(sender)); w += PyBytes_GET_SIZE(sender);
        *w++ = '}';
        PyObject *text = PyBytes_FromStringAndSize(p, w - p);
        if (p != buf) PyMem_Free(p);
        if (!text) goto fail;
        PyObject *item = Py_BuildValue("(LN)", t_ns, text);
        if (!item) goto fail;
        PyList_SET_ITEM(out, i, item);
    }
    return out;
bad:
    PyErr_SetString(PyExc_TypeError, "frames: (msg, bus, sender) tuples expected");
fail:
    Py_DECREF(out);
    return NULL;
}

/* ---------------------------------------------------------------------------------------------
   Per-step JSON topics, batched (log._JsonRows).  Each step, snapshot() copies the signals the
   topics log into one row of a float64 block: [t (s), t - h (s), k, then each source buffer
   whole].  Every batch, orjson writes the block's rows in one call ("[[..],[..]]", numbers as it
   writes them one message at a time), RowCells finds its cells, and a RowBatch a topic fills them
   into its template (literal JSON pieces and runs of cells): pack_messages writes those messages
   straight into the chunk. */
static PyObject *snapshot(PyObject *self, PyObject *args) {
    /* snapshot(block, row, t_ns, h_ns, k, sources): block a C-contiguous 2-D float64 array, sources a
       tuple of C-contiguous float64 buffers whose sizes add up to its width less 3 */
    PyObject *block, *sources;
    Py_ssize_t row;
    long long t_ns, h_ns, k;
    if (!PyArg_ParseTuple(args, "OnLLLO!", &block, &row, &t_ns, &h_ns, &k, &PyTuple_Type, &sources)) return NULL;
    Py_buffer b;
    if (PyObject_GetBuffer(block, &b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE | PyBUF_ND) < 0) return NULL;
    if (b.ndim != 2 || b.itemsize != 8 || !b.format || strcmp(b.format, "d") != 0 || row < 0 || row >= b.shape[0]) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "snapshot: a 2-D float64 block and a row inside it");
        return NULL;
    }
    Py_ssize_t width = b.shape[1];
    double *out = (double *)b.buf + row * width;
    out[0] = (double)t_ns * 1e-9; /* as Python's t_ns * 1e-9 (an int below 2**53 converts exactly) */
    out[1] = (double)(t_ns - h_ns) * 1e-9;
    out[2] = (double)k;
    Py_ssize_t at = 3;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(sources); i++) {
        Py_buffer v;
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(sources, i), &v, PyBUF_C_CONTIGUOUS) < 0) { PyBuffer_Release(&b); return NULL; }
        Py_ssize_t n = v.len / 8;
        if (at + n > width) {
            PyBuffer_Release(&v);
            PyBuffer_Release(&b);
            PyErr_SetString(PyExc_ValueError, "snapshot: the sources are wider than the block");
            return NULL;
        }
        memcpy(out + at, v.buf, n * 8);
        at += n;
        PyBuffer_Release(&v);
    }
    PyBuffer_Release(&b);
    if (at != width) { PyErr_SetString(PyExc_ValueError, "snapshot: the sources do not fill the row"); return NULL; }
    Py_RETURN_NONE;
}

/* RowTemplate(pieces): a message's template for RowBatch, read once: bytes written as they
   are, and (first, end, kind) runs of a row's cells, joined by commas (kind 1: in [], 0: bare;
   2: one cell holding an integer, written without orjson's ".0") */
typedef struct { const char *text; Py_ssize_t len, first, end; int kind; } Piece;

typedef struct {
    PyObject_HEAD
    PyObject *pieces; /* the tuple (it owns the bytes the pieces point into) */
    Piece *piece;
    Py_ssize_t n, width; /* width: the cells it needs a row to have */
} RowTemplate;

static int RowTemplate_traverse(RowTemplate *self, visitproc visit, void *arg) {
    Py_VISIT(self->pieces);
    return 0;
}

static int RowTemplate_clear(RowTemplate *self) {
    self->n = 0; /* the pieces point into the tuple's bytes: none are left to write */
    Py_CLEAR(self->pieces);
    return 0;
}

static void RowTemplate_dealloc(RowTemplate *self) {
    PyObject_GC_UnTrack(self);
    RowTemplate_clear(self);
    PyMem_Free(self->piece);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int RowTemplate_init(RowTemplate *self, PyObject *args, PyObject *kw) {
    PyObject *pieces;
    if (!PyArg_ParseTuple(args, "O!", &PyTuple_Type, &pieces)) return -1;
    Py_ssize_t n = PyTuple_GET_SIZE(pieces);
    Piece *p = PyMem_Calloc(n ? n : 1, sizeof(Piece));
    if (!p) { PyErr_NoMemory(); return -1; }
    Py_ssize_t width = 0;
    for (Py_ssize_t j = 0; j < n; j++) {
        PyObject *o = PyTuple_GET_ITEM(pieces, j);
        if (PyBytes_Check(o)) {
            p[j].text = PyBytes_AS_STRING(o);
            p[j].len = PyBytes_GET_SIZE(o);
            continue;
        }
        if (!PyArg_ParseTuple(o, "nni", &p[j].first, &p[j].end, &p[j].kind) || p[j].first < 0 || p[j].first > p[j].end ||
            p[j].kind < 0 || p[j].kind > 2 || (p[j].kind == 2 && p[j].end != p[j].first + 1)) {
            PyMem_Free(p);
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "RowTemplate: (first, end, kind) runs of cells");
            return -1;
        }
        if (p[j].end > width) width = p[j].end;
    }
    PyMem_Free(self->piece);
    self->piece = p;
    self->n = n;
    self->width = width;
    Py_XSETREF(self->pieces, Py_NewRef(pieces));
    return 0;
}

static PyTypeObject RowTemplateType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.RowTemplate",
    .tp_basicsize = sizeof(RowTemplate),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)RowTemplate_traverse,
    .tp_clear = (inquiry)RowTemplate_clear,
    .tp_doc = "RowTemplate(pieces): a message template for RowBatch (see the source).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RowTemplate_init,
    .tp_dealloc = (destructor)RowTemplate_dealloc,
};

/* The cells of orjson's text of a (rows x width) array: *cell gets each cell's start and end
   offsets, row by row (PyMem_Malloc'd), *nrows the rows; -1 with ValueError if it is not that. */
static int scan_cells(const char *text, Py_ssize_t len, Py_ssize_t width, Py_ssize_t **cell_out, Py_ssize_t *nrows) {
    Py_ssize_t cap = 0, ncell = 0, i = 0;
    Py_ssize_t *cell = NULL;
    if (width < 1 || len < 2 || text[0] != '[') goto malformed;
    i = 1;
    if (text[i] != ']') {
        for (;;) {
            if (i >= len || text[i] != '[') goto malformed;
            i++;
            for (Py_ssize_t c = 0; c < width; c++) {
                Py_ssize_t a = i;
                i += (Py_ssize_t)strcspn(text + i, ",]"); /* (bytes end in a NUL) */
                if (i >= len || i == a) goto malformed;
                if (ncell + 1 > cap) {
                    cap = cap ? 2 * cap : 1024;
                    Py_ssize_t *grown = PyMem_Realloc(cell, cap * 2 * sizeof(Py_ssize_t));
                    if (!grown) { PyMem_Free(cell); PyErr_NoMemory(); return -1; }
                    cell = grown;
                }
                cell[2 * ncell] = a;
                cell[2 * ncell + 1] = i;
                ncell++;
                if (c + 1 < width) {
                    if (text[i] != ',') goto malformed;
                    i++;
                }
            }
            if (i >= len || text[i] != ']') goto malformed;
            i++;
            if (i < len && text[i] == ',') { i++; continue; }
            break;
        }
    }
    if (i >= len || text[i] != ']') goto malformed;
    *cell_out = cell;
    *nrows = ncell / width;
    return 0;
malformed:
    PyMem_Free(cell);
    PyErr_Format(PyExc_ValueError, "RowCells: not a %zd-column array's JSON at offset %zd", width, i);
    return -1;
}

/* One message: the template filled from one row's cells rc (start, end pairs) of text, written to
   *buf (of *cap bytes, grown as needed); its length, or -1 (no memory). */
static Py_ssize_t assemble(const RowTemplate *tmpl, const Py_ssize_t *rc, const char *text, char **buf, Py_ssize_t *cap) {
    Py_ssize_t used = 0;
    for (Py_ssize_t j = 0; j < tmpl->n; j++) {
        const Piece *pc = &tmpl->piece[j];
        Py_ssize_t first = pc->first, end = pc->end;
        Py_ssize_t need = pc->text ? pc->len : 2 + (end > first ? rc[2 * (end - 1) + 1] - rc[2 * first] : 0);
        if (used + need > *cap) {
            Py_ssize_t grown_cap = 2 * (used + need) + 256;
            char *grown = PyMem_Realloc(*buf, grown_cap);
            if (!grown) { PyErr_NoMemory(); return -1; }
            *buf = grown;
            *cap = grown_cap;
        }
        char *w = *buf;
        if (pc->text) {
            memcpy(w + used, pc->text, need);
            used += need;
            continue;
        }
        if (pc->kind == 1) w[used++] = '[';
        if (end > first) {  /* the cells and the commas between them, as orjson wrote them */
            Py_ssize_t a = rc[2 * first], b = rc[2 * (end - 1) + 1];
            /* an integer below 2**53 is written "N.0" by orjson (exponents start at 1e16) */
            if (pc->kind == 2 && b - a >= 3 && text[b - 2] == '.' && text[b - 1] == '0') b -= 2;
            memcpy(w + used, text + a, b - a);
            used += b - a;
        }
        if (pc->kind == 1) w[used++] = ']';
    }
    return used;
}

/* RowCells(text, width): orjson's text of a (rows x width) array, its cells found once. */
typedef struct {
    PyObject_HEAD
    PyObject *text; /* bytes */
    Py_ssize_t *cell, nrows, width;
} RowCells;

static int RowCells_traverse(RowCells *self, visitproc visit, void *arg) {
    Py_VISIT(self->text);
    return 0;
}

static int RowCells_clear(RowCells *self) {
    self->nrows = 0; /* the cells are offsets into the text */
    Py_CLEAR(self->text);
    return 0;
}

static void RowCells_dealloc(RowCells *self) {
    PyObject_GC_UnTrack(self);
    RowCells_clear(self);
    PyMem_Free(self->cell);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int RowCells_init(RowCells *self, PyObject *args, PyObject *kw) {
    PyObject *text;
    Py_ssize_t width;
    if (!PyArg_ParseTuple(args, "O!n", &PyBytes_Type, &text, &width)) return -1;
    Py_ssize_t *cell = NULL, nrows;
    if (scan_cells(PyBytes_AS_STRING(text), PyBytes_GET_SIZE(text), width, &cell, &nrows) < 0) return -1;
    PyMem_Free(self->cell);
    self->cell = cell;
    self->nrows = nrows;
    self->width = width;
    Py_XSETREF(self->text, Py_NewRef(text));
    return 0;
}

static PyTypeObject RowCellsType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.RowCells",
    .tp_basicsize = sizeof(RowCells),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)RowCells_traverse,
    .tp_clear = (inquiry)RowCells_clear,
    .tp_doc = "RowCells(text, width): orjson's text of a 2-D array, cut into its cells.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RowCells_init,
    .tp_dealloc = (destructor)RowCells_dealloc,
};

/* RowBatch(cells, template, rows, log_times): a sequence of messages (log_time, json bytes), message
   i being row rows[i] of cells filled into template; or RowBatch(cells, [template a row], None,
   log_times): row i by templates[i].  Made on demand: McapWriter.add_messages hands a RowBatch to
   pack_messages, which writes each message straight into the chunk. */
typedef struct {
    PyObject_HEAD
    RowCells *cells;
    PyObject *tmpl;   /* a RowTemplate, or a list of them (one a row) */
    Py_ssize_t *rows; /* NULL: row i */
    PyObject *times;  /* list of int */
    Py_ssize_t n;
} RowBatch;

static int RowBatch_traverse(RowBatch *self, visitproc visit, void *arg) {
    Py_VISIT(self->cells);
    Py_VISIT(self->tmpl);
    Py_VISIT(self->times);
    return 0;
}

static int RowBatch_clear(RowBatch *self) {
    self->n = 0; /* an empty sequence from now on */
    Py_CLEAR(self->cells);
    Py_CLEAR(self->tmpl);
    Py_CLEAR(self->times);
    return 0;
}

static void RowBatch_dealloc(RowBatch *self) {
    PyObject_GC_UnTrack(self);
    RowBatch_clear(self);
    PyMem_Free(self->rows);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int RowBatch_init(RowBatch *self, PyObject *args, PyObject *kw) {
    PyObject *cells, *tmpl, *rows, *times;
    if (!PyArg_ParseTuple(args, "O!OOO!", &RowCellsType, &cells, &tmpl, &rows, &PyList_Type, &times)) return -1;
    RowCells *c = (RowCells *)cells;
    Py_ssize_t n = PyList_GET_SIZE(times);
    Py_ssize_t *rs = NULL;
    if (rows == Py_None) {
        if (!PyList_Check(tmpl) || PyList_GET_SIZE(tmpl) != n) {
            PyErr_SetString(PyExc_ValueError, "RowBatch: a template and a log time a row");
            return -1;
        }
        if (n > c->nrows) { PyErr_SetString(PyExc_IndexError, "RowBatch: more messages than rows"); return -1; }
        for (Py_ssize_t i = 0; i < n; i++)
            if (!Py_IS_TYPE(PyList_GET_ITEM(tmpl, i), &RowTemplateType) ||
                ((RowTemplate *)PyList_GET_ITEM(tmpl, i))->width > c->width) {
                PyErr_SetString(PyExc_TypeError, "RowBatch: RowTemplates within the row");
                return -1;
            }
    } else {
        if (!Py_IS_TYPE(tmpl, &RowTemplateType) || ((RowTemplate *)tmpl)->width > c->width) {
            PyErr_SetString(PyExc_TypeError, "RowBatch: a RowTemplate within the row");
            return -1;
        }
        PyObject *seq = PySequence_Fast(rows, "RowBatch: rows must be a sequence");
        if (!seq) return -1;
        if (PySequence_Fast_GET_SIZE(seq) != n) {
            Py_DECREF(seq);
            PyErr_SetString(PyExc_ValueError, "RowBatch: a log time a row");
            return -1;
        }
        rs = PyMem_Calloc(n ? n : 1, sizeof(Py_ssize_t));
        if (!rs) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
        for (Py_ssize_t i = 0; i < n; i++) {
            rs[i] = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(seq, i));
            if ((rs[i] == -1 && PyErr_Occurred()) || rs[i] < 0 || rs[i] >= c->nrows) {
                if (!PyErr_Occurred()) PyErr_SetString(PyExc_IndexError, "RowBatch: a row outside the block");
                PyMem_Free(rs);
                Py_DECREF(seq);
                return -1;
            }
        }
        Py_DECREF(seq);
    }
    for (Py_ssize_t i = 0; i < n; i++)
        if (!PyLong_Check(PyList_GET_ITEM(times, i))) {
            PyMem_Free(rs);
            PyErr_SetString(PyExc_TypeError, "RowBatch: integer log times");
            return -1;
        }
    PyMem_Free(self->rows);
    self->rows = rs;
    self->n = n;
    Py_XSETREF(self->cells, (RowCells *)Py_NewRef(cells));
    Py_XSETREF(self->tmpl, Py_NewRef(tmpl));
    Py_XSETREF(self->times, Py_NewRef(times));
    return 0;
}

/* message i's JSON, assembled into *buf (grown as needed); its length, or -1 */
static Py_ssize_t rowbatch_text(RowBatch *self, Py_ssize_t i, char **buf, Py_ssize_t *cap) {
    const RowCells *c = self->cells;
    Py_ssize_t r = self->rows ? self->rows[i] : i;
    const RowTemplate *tmpl = (const RowTemplate *)(self->rows ? self->tmpl : PyList_GET_ITEM(self->tmpl, i));
    return assemble(tmpl, c->cell + 2 * r * c->width, PyBytes_AS_STRING(c->text), buf, cap);
}

static Py_ssize_t RowBatch_len(RowBatch *self) { return self->n; }

static PyObject *RowBatch_item(RowBatch *self, Py_ssize_t i) {
    if (i < 0 || i >= self->n) { PyErr_SetString(PyExc_IndexError, "RowBatch index out of range"); return NULL; }
    char *buf = NULL;
    Py_ssize_t cap = 0, len = rowbatch_text(self, i, &buf, &cap);
    PyObject *data = len < 0 ? NULL : PyBytes_FromStringAndSize(buf, len);
    PyMem_Free(buf);
    if (!data) return NULL;
    PyObject *item = PyTuple_Pack(2, PyList_GET_ITEM(self->times, i), data);
    Py_DECREF(data);
    return item;
}

static PySequenceMethods RowBatch_as_sequence = {.sq_length = (lenfunc)RowBatch_len, .sq_item = (ssizeargfunc)RowBatch_item};

static PyTypeObject RowBatchType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.RowBatch",
    .tp_basicsize = sizeof(RowBatch),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)RowBatch_traverse,
    .tp_clear = (inquiry)RowBatch_clear,
    .tp_doc = "RowBatch(cells, template, rows, log_times): messages (log_time, json) made from rows on demand.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RowBatch_init,
    .tp_dealloc = (destructor)RowBatch_dealloc,
    .tp_as_sequence = &RowBatch_as_sequence,
};

static PyObject *pack_messages(PyObject *self, PyObject *args) {
    /* pack_messages(buf, index, channel_id, messages, start, limit) -> (next, t_min, t_max)
       MCAP Message records (opcode 0x05: length, channel id, sequence 0, log time, publish time =
       log time, data) for messages[start:] ((log_time ns, data) pairs, or a RowBatch, whose
       messages are assembled straight into buf) appended to bytearray buf, each record's
       (log_time, offset) appended to bytearray index as <QQ; stops after the record that takes buf
       to limit bytes or more.  t_min/t_max: of the records packed (None if none). */
    PyObject *buf, *index, *messages;
    unsigned int channel;
    Py_ssize_t start, limit;
    if (!PyArg_ParseTuple(args, "O!O!IOnn", &PyByteArray_Type, &buf, &PyByteArray_Type, &index, &channel, &messages,
                          &start, &limit))
        return NULL;
    RowBatch *rb = Py_IS_TYPE(messages, &RowBatchType) ? (RowBatch *)messages : NULL;
    PyObject *seq = rb ? Py_NewRef(messages) : PySequence_Fast(messages, "messages must be a sequence");
    if (!seq) return NULL;
    Py_ssize_t n = rb ? rb->n : PySequence_Fast_GET_SIZE(seq), i = start;
    long long tmin = 0, tmax = 0;
    int any = 0;
    char *scratch = NULL;
    Py_ssize_t cap = 0;
    for (; i < n; i++) {
        PyObject *to;
        const char *data;
        Py_ssize_t len;
        if (rb) {
            to = PyList_GET_ITEM(rb->times, i);
            if ((len = rowbatch_text(rb, i, &scratch, &cap)) < 0) goto fail;
            data = scratch;
        } else {
            PyObject *item = PySequence_Fast_GET_ITEM(seq, i);
            if (!PyTuple_Check(item) || PyTuple_GET_SIZE(item) != 2) {
                PyErr_SetString(PyExc_TypeError, "messages: (log_time, bytes) pairs expected");
                goto fail;
            }
            to = PyTuple_GET_ITEM(item, 0);
            PyObject *d = PyTuple_GET_ITEM(item, 1);
            if (!PyBytes_Check(d)) { PyErr_SetString(PyExc_TypeError, "message data must be bytes"); goto fail; }
            data = PyBytes_AS_STRING(d);
            len = PyBytes_GET_SIZE(d);
        }
        unsigned long long t = PyLong_AsUnsignedLongLong(to);
        if (t == (unsigned long long)-1 && PyErr_Occurred()) goto fail;
        Py_ssize_t offset = PyByteArray_GET_SIZE(buf);
        if (PyByteArray_Resize(buf, offset + 31 + len) < 0) goto fail;
        uint8_t *p = (uint8_t *)PyByteArray_AS_STRING(buf) + offset;
        uint64_t reclen = 22 + (uint64_t)len;
        p[0] = 0x05;
        for (int b = 0; b < 8; b++) p[1 + b] = (uint8_t)(reclen >> (8 * b));
        p[9] = (uint8_t)channel;
        p[10] = (uint8_t)(channel >> 8);
        memset(p + 11, 0, 4);
        for (int b = 0; b < 8; b++) p[15 + b] = p[23 + b] = (uint8_t)(t >> (8 * b));
        memcpy(p + 31, data, len);
        Py_ssize_t at = PyByteArray_GET_SIZE(index);
        if (PyByteArray_Resize(index, at + 16) < 0) goto fail;
        uint8_t *e = (uint8_t *)PyByteArray_AS_STRING(index) + at;
        for (int b = 0; b < 8; b++) {
            e[b] = (uint8_t)(t >> (8 * b));
            e[8 + b] = (uint8_t)((uint64_t)offset >> (8 * b));
        }
        if (!any || (long long)t < tmin) tmin = (long long)t;
        if (!any || (long long)t > tmax) tmax = (long long)t;
        any = 1;
        if (PyByteArray_GET_SIZE(buf) >= limit) { i++; break; }
    }
    PyMem_Free(scratch);
    Py_DECREF(seq);
    if (!any) return Py_BuildValue("(nOO)", i, Py_None, Py_None);
    return Py_BuildValue("(nLL)", i, tmin, tmax);
fail:
    PyMem_Free(scratch);
    Py_DECREF(seq);
    return NULL;
}

/* decode_frames(frames, decoders, templates, block) -> (templates, log_times, left): the frames
   (msg, bus, sender) the network put on its buses, each decoded into the next row of block by
   its RxFrame (decoders: {id: RxFrame}), the row's template that of templates[(id, bus, sender)]
   and its log time the frame's (a RowBatch of those makes the /can/signals messages); a frame failing
   its checksum is left out; a frame this cannot finish (no decoder or template yet, not a plain
   message of its length) is in left as (its index in frames, the rows before it), for the
   Python twin.  The block has a row a frame at least. */
static PyObject *decode_frames(PyObject *self, PyObject *args) {
    PyObject *frames, *decoders, *templates, *block;
    if (!PyArg_ParseTuple(args, "O!O!O!O", &PyList_Type, &frames, &PyDict_Type, &decoders, &PyDict_Type, &templates,
                          &block))
        return NULL;
    Py_buffer b;
    if (block_rows(block, &b, "decode_frames") < 0) return NULL;
    Py_ssize_t n = PyList_GET_SIZE(frames), row = 0;
    if (b.shape[0] < n) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "decode_frames: a block with a row a frame");
        return NULL;
    }
    PyObject *tmpls = PyList_New(0), *times = PyList_New(0), *left = PyList_New(0);
    if (!tmpls || !times || !left) goto fail;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *entry = PyList_GET_ITEM(frames, i);
        if (!PyTuple_Check(entry) || PyTuple_GET_SIZE(entry) != 3 || !Py_IS_TYPE(PyTuple_GET_ITEM(entry, 0), message_type))
            goto python;
        PyObject *msg = PyTuple_GET_ITEM(entry, 0), *ident = SLOT(msg, M_ID);
        if (!ident) goto python;
        PyObject *rx = PyDict_GetItemWithError(decoders, ident);
        if (!rx) { if (PyErr_Occurred()) goto fail; goto python; }
        if (!Py_IS_TYPE(rx, &RxFrameType)) goto python;
        PyObject *key = PyTuple_Pack(3, ident, PyTuple_GET_ITEM(entry, 1), PyTuple_GET_ITEM(entry, 2));
        if (!key) goto fail;
        PyObject *tmpl = PyDict_GetItemWithError(templates, key);
        Py_DECREF(key);
        if (!tmpl) { if (PyErr_Occurred()) goto fail; goto python; }
        if (!Py_IS_TYPE(tmpl, &RowTemplateType)) goto python;
        long long t = decode_row_core((RxFrame *)rx, msg, (double *)b.buf + row * b.shape[1], b.shape[1]);
        if (t == -1) continue;
        if (t < 0) goto python;
        PyObject *t_obj = PyLong_FromLongLong(t);
        if (!t_obj) goto fail;
        int rc = PyList_Append(times, t_obj);
        Py_DECREF(t_obj);
        if (rc < 0 || PyList_Append(tmpls, tmpl) < 0) goto fail;
        row++;
        continue;
    python:;
        PyObject *item = Py_BuildValue("(nn)", i, row);
        if (!item) goto fail;
        if (PyList_Append(left, item) < 0) { Py_DECREF(item); goto fail; }
        Py_DECREF(item);
    }
    PyBuffer_Release(&b);
    return Py_BuildValue("(NNN)", tmpls, times, left);
fail:
    PyBuffer_Release(&b);
    Py_XDECREF(tmpls);
    Py_XDECREF(times);
    Py_XDECREF(left);
    return NULL;
}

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
typedef struct {
    int type;
    void *fn;
    const unsigned int *vr;
    size_t nvr, n;
    void *values;
    Py_ssize_t start;
    double *last;
    int have_last;
    double lo, hi_excl;  /* an integer type's range: lo <= r < hi_excl (both exact in a double) */
} Typed;

typedef int (*fmi2_typed_t)(void *, const unsigned int *, size_t, void *);
typedef int (*fmi3_typed_t)(void *, const unsigned int *, size_t, void *, size_t);

typedef struct {
    PyObject_HEAD
    int version;
    void *set, *step, *get, *instance;
    Typed *tin, *tout;
    int ntin, ntout;
    const unsigned int *in_vr, *out_vr;
    size_t n_in_vr, n_out_vr, n_in, n_out;
    double *in, *out;
    bool event, terminate, early;
    double last_time;
    PyObject *keep; /* whatever owns the memory the pointers point into */
} FmiStepper;

static void typed_free(Typed *t, int n) {
    for (int i = 0; i < n && t; i++) PyMem_Free(t[i].last);
    PyMem_Free(t);
}

static int FmiStepper_traverse(FmiStepper *self, visitproc visit, void *arg) {
    Py_VISIT(self->keep);
    return 0;
}

static int FmiStepper_clear(FmiStepper *self) {
    self->instance = NULL; /* every pointer points into what keep owns: no step from now on */
    Py_CLEAR(self->keep);
    return 0;
}

static void FmiStepper_dealloc(FmiStepper *self) {
    PyObject_GC_UnTrack(self);
    FmiStepper_clear(self);
    typed_free(self->tin, self->ntin);
    typed_free(self->tout, self->ntout);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int FmiStepper_init(FmiStepper *self, PyObject *args, PyObject *kw) {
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

static int fmistepper_step(FmiStepper *self, double t, double h);

static PyObject *FmiStepper_call(FmiStepper *self, PyObject *args, PyObject *kw) {
    double t, h;
    if (!PyArg_ParseTuple(args, "dd", &t, &h)) return NULL;
    if (!self->instance) { PyErr_SetString(PyExc_RuntimeError, "FmiStepper: not initialised or cleared"); return NULL; }
    return PyLong_FromLong(fmistepper_step(self, t, h));
}

static int fmistepper_step(FmiStepper *self, double t, double h) {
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

static PyTypeObject FmiStepperType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.FmiStepper",
    .tp_basicsize = sizeof(FmiStepper),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)FmiStepper_traverse,
    .tp_clear = (inquiry)FmiStepper_clear,
    .tp_doc = "stepper(t, h) -> 0 | stage * 16 + status: set inputs, do step, get outputs.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)FmiStepper_init,
    .tp_dealloc = (destructor)FmiStepper_dealloc,
    .tp_call = (ternaryfunc)FmiStepper_call,
    .tp_methods = FmiStepper_methods,
};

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

static PyTypeObject StepPlanType = {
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

static void TrackingErrors_dealloc(TrackingErrors *self) {
    PyObject_GC_UnTrack(self);
    TrackingErrors_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int TrackingErrors_init(TrackingErrors *self, PyObject *args, PyObject *kw) {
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

static PyTypeObject TrackingErrorsType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.TrackingErrors",
    .tp_basicsize = sizeof(TrackingErrors),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)TrackingErrors_traverse,
    .tp_clear = (inquiry)TrackingErrors_clear,
    .tp_doc = "TrackingErrors(q, q_ref, e, max, sq, band, last_out): errors(t_ns) (see the source).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)TrackingErrors_init,
    .tp_dealloc = (destructor)TrackingErrors_dealloc,
    .tp_call = (ternaryfunc)TrackingErrors_call,
};

static PyObject *exp_square(PyObject *self, PyObject *args) {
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

static int RateWatch_traverse(RateWatch *self, visitproc visit, void *arg) {
    Py_VISIT(self->keep);
    return 0;
}

static int RateWatch_clear(RateWatch *self) {
    self->n = 0; /* v and ref point into what keep owns: no joint is read from now on */
    Py_CLEAR(self->keep);
    return 0;
}

static void RateWatch_dealloc(RateWatch *self) {
    PyObject_GC_UnTrack(self);
    RateWatch_clear(self);
    PyMem_Free(self->last);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int RateWatch_init(RateWatch *self, PyObject *args, PyObject *kw) {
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

static PyTypeObject RateWatchType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.RateWatch",
    .tp_basicsize = sizeof(RateWatch),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)RateWatch_traverse,
    .tp_clear = (inquiry)RateWatch_clear,
    .tp_doc = "watch() -> bitmask of the joints whose sign(v - v_ref) changed since its last non-zero value.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RateWatch_init,
    .tp_dealloc = (destructor)RateWatch_dealloc,
    .tp_call = (ternaryfunc)RateWatch_call,
};

/* --------------------------------------------------------------------------------------------- */
/* A process killed by a fatal signal (an FMU's segfault, abort, stack overflow) says so in one
   line before it dies, instead of nothing: async-signal-safe write(2) of a message fixed
   beforehand, then the default action (the exit status still names the signal). */
static char crash_text[1024];
static size_t crash_len;
static char crash_stack[1 << 16];  /* the handler's own stack: a stack overflow left none */

static void crash_handler(int sig) {
    static const char *names[] = {[SIGSEGV] = "SIGSEGV", [SIGBUS] = "SIGBUS", [SIGFPE] = "SIGFPE",
                                  [SIGILL] = "SIGILL", [SIGABRT] = "SIGABRT"};
    const char *name = (sig > 0 && sig < (int)(sizeof names / sizeof *names) && names[sig]) ? names[sig] : "a signal";
    ssize_t w = write(2, "testbench: killed by ", 21);
    w = write(2, name, strlen(name));
    w = write(2, crash_text, crash_len);
    (void)w;
    signal(sig, SIG_DFL);
    raise(sig);
}

static PyObject *install_crash_message(PyObject *self, PyObject *arg) {
    Py_ssize_t n;
    const char *text = PyUnicode_AsUTF8AndSize(arg, &n);
    if (!text) return NULL;
    if ((size_t)n >= sizeof crash_text) n = sizeof crash_text - 1;
    memcpy(crash_text, text, n);
    crash_len = (size_t)n;
    stack_t ss = {.ss_sp = crash_stack, .ss_size = sizeof crash_stack, .ss_flags = 0};
    sigaltstack(&ss, NULL);
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = crash_handler;
    sa.sa_flags = SA_ONSTACK | SA_RESETHAND;
    sigemptyset(&sa.sa_mask);
    int sigs[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};
    for (size_t i = 0; i < sizeof sigs / sizeof *sigs; i++) sigaction(sigs[i], &sa, NULL);
    Py_RETURN_NONE;
}

/* all_finite(values): whether every element of a contiguous float64 array is finite: the
 * master's end-of-step check (its Python twin: math.isfinite(values.dot(zeros)), NaN and
 * infinity alike making the dot product non-finite), at a fifth of numpy's call cost. */
static PyObject *all_finite(PyObject *self, PyObject *arg) {
    Py_buffer b;
    if (PyObject_GetBuffer(arg, &b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (b.itemsize != (Py_ssize_t)sizeof(double) || !b.format || strcmp(b.format, "d") != 0) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_TypeError, "all_finite: expected a contiguous float64 array");
        return NULL;
    }
    const double *x = (const double *)b.buf;
    Py_ssize_t n = b.len / (Py_ssize_t)sizeof(double);
    int ok = 1;
    for (Py_ssize_t i = 0; i < n; i++)
        if (!isfinite(x[i])) {
            ok = 0;
            break;
        }
    PyBuffer_Release(&b);
    return PyBool_FromLong(ok);
}

static PyMethodDef module_methods[] = {
    {"all_finite", all_finite, METH_O, "all_finite(values) -> bool: every element of a float64 array is finite"},
    {"install_crash_message", install_crash_message, METH_O,
     "install_crash_message(text): on a fatal signal, write 'testbench: killed by SIG...' + text to stderr"},
    {"configure", configure, METH_VARARGS, "configure(crc8_table, can.Message): once, before anything else"},
    {"make_message", make_message, METH_VARARGS, "make_message(timestamp, id, extended, data, dlc, channel)"},
    {"close_budgets", close_budgets, METH_O, "close_budgets(buses): close the step's bit budgets"},
    {"format_frames", format_frames, METH_VARARGS, "format_frames(frames, cache, quote)"},
    {"pack_messages", pack_messages, METH_VARARGS, "pack_messages(buf, index, channel_id, messages, start, limit)"},
    {"snapshot", snapshot, METH_VARARGS, "snapshot(block, row, t_ns, h_ns, k, sources): one step's row of JSON topics"},
    {"decode_frames", decode_frames, METH_VARARGS, "decode_frames(frames, decoders, templates, block): /can/signals rows"},
    {"exp_square", exp_square, METH_VARARGS, "exp_square(out, final, span, alpha, t): the trajectory's outputs"},
    {NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "testbench._speedups",
                                    "The per-step hot paths of a run in C (see the source's header).", -1,
                                    module_methods};

PyMODINIT_FUNC PyInit__speedups(void) {
    PyTypeObject *types[] = {&BusBudgetType, &TxFrameType, &TxNodeType, &RxFrameType, &RxNodeType, &FmiStepperType,
                             &RateWatchType, &RowTemplateType, &StepPlanType, &TrackingErrorsType, &RowCellsType,
                             &RowBatchType};
    for (size_t i = 0; i < sizeof types / sizeof *types; i++)
        if (PyType_Ready(types[i]) < 0) return NULL;
    str_bits_left = PyUnicode_InternFromString("bits_left");
    str_frames = PyUnicode_InternFromString("frames");
    str_route = PyUnicode_InternFromString("_route");
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    for (size_t i = 0; i < sizeof types / sizeof *types; i++) {
        Py_INCREF(types[i]);
        PyModule_AddObject(m, strrchr(types[i]->tp_name, '.') + 1, (PyObject *)types[i]);
    }
    return m;
}
