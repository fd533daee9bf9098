/* can.c: CAN in C.  Python twins: testbench/can/codec.py (layouts, encode, decode, E2E),
   testbench/can/node.py (a node's transmit and receive: CanNode), testbench/can/budget.py and
   network.py (the bit budget: BitBudget, CanNetwork.put and begin_step), can.Message. */
#include "speedups.h"

static uint8_t crc_table[256];
static int configured = 0;
PyTypeObject *message_type = NULL;
/* offsets of can.Message's slots */
static const char *message_slots[M_N] = {"timestamp", "arbitration_id", "is_extended_id", "is_remote_frame",
                                         "is_error_frame", "channel", "dlc", "data", "is_fd", "is_rx",
                                         "bitrate_switch", "error_state_indicator"};
Py_ssize_t slot_offset[M_N];
PyObject *str_bits_left, *str_frames, *str_route;

PyObject *configure(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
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
PyObject *new_message(PyObject *stamp, PyObject *ident, int extended, PyObject *data, PyObject *dlc,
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

PyObject *make_message(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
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
   Here each signal is read and written through a window of at most 8 bytes of the payload that
   holds it, as one 64-bit word in the signal's byte order: the same bits.  A signal of up to 53
   bits fits any window at any bit position; one of 54 to 64 bits only where its window holds it
   (byte-aligned 64-bit integers, as the rig's I/O frames are: iolink.py), and if it is signed.
   A frame of at most 8 bytes is one window, the whole payload. */
#define MAX_DLC 64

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
    L->sec.on = 0;
    L->sec.wire = dlc;
    return 0;
}

/* ---------------------------------------------------------------------------------------------
   SecOC (testbench/can/secoc.py, the twin): after the authentic payload a trailer of fbits + mbits
   bits, most significant first: the truncated freshness value (the trip counter's low tbits, the
   message counter's low cbits), the MAC's mbits most significant bits, zeros to the byte; then
   zero padding to the wire length.  MAC: HMAC-SHA256 over the data ID (4 bytes big-endian), the
   payload and the full freshness value (trip << 32 | counter, 8 bytes big-endian). */

/* sec: None, or (key, wire, freshness_bits, trip_bits, mac_bits, trip, data_id) */
static int parse_secoc(Layout *L, PyObject *sec) {
    if (sec == NULL || sec == Py_None) return 0;
    Secoc *s = &L->sec;
    const char *key;
    Py_ssize_t nkey;
    unsigned int trip;
    unsigned long data_id;
    if (!PyArg_ParseTuple(sec, "y#iiiiIk", &key, &nkey, &s->wire, &s->fbits, &s->tbits, &s->mbits, &trip, &data_id))
        return -1;
    s->cbits = s->fbits - s->tbits;
    s->trailer = (s->fbits + s->mbits + 7) / 8;
    if (s->mbits < 1 || s->mbits > 256 || s->tbits < 0 || s->tbits > 32 || s->cbits < 2 || s->cbits > 32 ||
        s->wire < L->dlc + s->trailer || s->wire > MAX_DLC || nkey < 1) {
        PyErr_SetString(PyExc_ValueError, "SecOC layout: bit lengths or the wire length out of range");
        return -1;
    }
    s->pad_shift = 8 * s->trailer - s->fbits - s->mbits;
    s->trip = trip;
    s->trip_tag = s->tbits ? trip & (uint32_t)((1ull << s->tbits) - 1) : 0;
    s->data_id = (uint32_t)data_id;
    s->cmask = (1ull << s->cbits) - 1;
    tb_hmac_init(&s->key, (const unsigned char *)key, (size_t)nkey);
    s->on = 1;
    return 0;
}

static inline int wire_of(const Layout *L) { return L->sec.on ? L->sec.wire : L->dlc; }

static inline void put_bits(uint8_t *d, int *pos, uint64_t v, int n) { /* n bits of v, most significant first */
    for (int i = n - 1; i >= 0; i--, (*pos)++)
        if ((v >> i) & 1) d[*pos / 8] |= (uint8_t)(0x80 >> (*pos % 8));
}

static inline uint64_t get_bits(const uint8_t *d, int *pos, int n) {
    uint64_t v = 0;
    for (int i = 0; i < n; i++, (*pos)++) v = (v << 1) | ((d[*pos / 8] >> (7 - *pos % 8)) & 1);
    return v;
}

static void secoc_mac(const Layout *L, const uint8_t *d, uint64_t counter, unsigned char mac[32]) {
    const Secoc *s = &L->sec;
    unsigned char id[4], fv[8];
    uint64_t full = ((uint64_t)s->trip << 32) | (counter & 0xFFFFFFFFull);
    for (int i = 0; i < 4; i++) id[i] = (unsigned char)(s->data_id >> (24 - 8 * i));
    for (int i = 0; i < 8; i++) fv[i] = (unsigned char)(full >> (56 - 8 * i));
    tb_hmac3(&s->key, id, 4, d, (size_t)L->dlc, fv, 8, mac);
}

/* the trailer and padding after the dlc payload bytes of d, for message counter counter */
static void secoc_protect(const Layout *L, uint8_t *d, uint64_t counter) {
    const Secoc *s = &L->sec;
    unsigned char mac[32];
    secoc_mac(L, d, counter, mac);
    uint8_t *t = d + L->dlc;
    memset(t, 0, (size_t)(s->wire - L->dlc));
    int pos = 0;
    put_bits(t, &pos, ((uint64_t)s->trip_tag << s->cbits) | (counter & s->cmask), s->fbits);
    for (int left = s->mbits, i = 0; left > 0; left -= 8, i++) put_bits(t, &pos, mac[i] >> (left < 8 ? 8 - left : 0), left < 8 ? left : 8);
}

/* 0 fresh and authentic (*counter set), 5 not fresh, 4 the MAC fails; last: -1 for none yet */
static int secoc_verify(const Layout *L, const uint8_t *d, long long last, long long *counter) {
    const Secoc *s = &L->sec;
    const uint8_t *t = d + L->dlc;
    int pos = 0;
    uint64_t fv = get_bits(t, &pos, s->fbits);
    if ((fv >> s->cbits) != s->trip_tag) return 5;  /* another run's trip */
    uint64_t delta = ((fv & s->cmask) - (uint64_t)last) & s->cmask;
    if (delta == 0 || delta > (s->cmask >> 1) + 1) return 5;  /* not ahead of the last accepted */
    long long n = last + (long long)delta;
    if (n >> 32) return 5;
    unsigned char mac[32];
    secoc_mac(L, d, (uint64_t)n, mac);
    for (int left = s->mbits, i = 0; left > 0; left -= 8, i++) {
        int k = left < 8 ? left : 8;
        if (get_bits(t, &pos, k) != (uint64_t)(mac[i] >> (8 - k))) return 4;
    }
    for (int i = L->dlc + s->trailer; i < s->wire; i++)
        if (d[i]) return 4;  /* padding, which no MAC covers, must be zero: every bit is checked */
    *counter = n;
    return 0;
}

PyObject *hmac_sha256(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
    /* hmac_sha256(key, data) -> bytes: for the tests (against hashlib and hmac) */
    const char *key, *data;
    Py_ssize_t nkey, ndata;
    if (!PyArg_ParseTuple(args, "y#y#", &key, &nkey, &data, &ndata)) return NULL;
    TbHmacKey k;
    unsigned char out[32];
    tb_hmac_init(&k, (const unsigned char *)key, (size_t)nkey);
    tb_hmac3(&k, (const unsigned char *)data, (size_t)ndata, NULL, 0, NULL, 0, out);
    return PyBytes_FromStringAndSize((const char *)out, 32);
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

PyTypeObject BusBudgetType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "testbench._speedups.BusBudget",
    .tp_basicsize = sizeof(BusBudget),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "A bus's bit budget and counts (the base of testbench.can.network._Bus).",
    .tp_new = PyType_GenericNew,
    .tp_members = BusBudget_members,
};

/* A frame fits this step's bits, or is longer than a step and the bus is idle at the step's
   start (nothing carried in, nothing sent yet): it then goes on into the next steps, as a real bus
   sends it.  (budget.py's budget_fits is its twin.) */
static inline int budget_fits(const BusBudget *bus, double bits) {
    return bus->bits_left >= bits || (bits > bus->bits_per_step && bus->bits_left >= bus->bits_per_step);
}

PyObject *close_budgets(PyObject *self, PyObject *buses) {
    (void)self;  /* (the C-API signature's) */
    /* close_budgets(buses): the step's accounting, as CanNetwork.begin_step does it */
    if (!PyTuple_Check(buses)) { PyErr_SetString(PyExc_TypeError, "a tuple of buses"); return NULL; }
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(buses); i++) {
        PyObject *o = PyTuple_GET_ITEM(buses, i);
        if (!PyObject_TypeCheck(o, &BusBudgetType)) { PyErr_SetString(PyExc_TypeError, "BusBudget expected"); return NULL; }
        BusBudget *b = (BusBudget *)o;
        double used = b->bits_per_step - b->bits_left;
        /* a frame longer than a step's bits is on the wire into the next steps: the step is full,
           and what is left of the frame is spent from the next step's bits */
        double carried = used > b->bits_per_step ? used - b->bits_per_step : 0.0;
        if (carried > 0) used = b->bits_per_step;
        b->bits_total += used;
        b->steps += 1;
        if (used > b->bits_max) b->bits_max = used;
        b->bits_left = b->bits_per_step - carried;
    }
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------------------------------------
   TxFrame */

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
        /* (an unsigned signal over 63 bits has raw values no long long holds: Python takes it) */
        if (g->length < 1 || g->length > 64 || (g->length > 63 && !g->is_signed) ||
            place(&g->at, dlc, g->shift, g->length, g->big_endian) < 0) {
            PyMem_Free(s);
            Py_DECREF(seq);
            PyErr_SetString(PyExc_ValueError, "only signals of 1 to 64 bits (signed over 63) within one 8-byte window");
            return -1;
        }
        g->mask = g->length == 64 ? ~0ull : (1ull << g->length) - 1;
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

