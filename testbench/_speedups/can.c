/* can.c: the DBC's frames in C, what tx.c and rx.c share.  Python twins: can.Message (made in C
   with its slots filled), testbench/can/codec.py (the layouts, the E2E CRC, the signals),
   testbench/can/secoc.py (SecOC's trailer), testbench/can/budget.py and network.py (the bit
   budget: BitBudget, CanNetwork.begin_step).  The frames a node sends are tx.c's, those it
   receives rx.c's. */
#include "speedups.h"

uint8_t crc_table[256];
int configured = 0;  /* (configure() ran: tx.c and rx.c check it) */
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

/* where the bits [shift, shift + length) of the dlc-byte payload read as one integer (big-endian
   if big_endian) lie: the window of min(8, dlc) bytes that starts (little-endian) or ends
   (big-endian) at the byte of the lowest bit; -1 if they are not within the payload */
int place(Place *p, int dlc, int shift, int length, int big_endian) {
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



int parse_layout(Layout *L, int dlc, PyObject *counter, int checksum_byte, int crc_seed) {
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
int parse_secoc(Layout *L, PyObject *sec) {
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
void secoc_protect(const Layout *L, uint8_t *d, uint64_t counter) {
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
int secoc_verify(const Layout *L, const uint8_t *d, long long last, long long *counter) {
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


/* ---------------------------------------------------------------------------------------------
   BusBudget: the base of network._Bus, so that C reads and spends the bit budget directly. */

static PyMemberDef BusBudget_members[] = {
    {"bits_per_step", T_DOUBLE, offsetof(BusBudget, bits_per_step), 0, "bits the bus carries a step"},
    {"bits_left", T_DOUBLE, offsetof(BusBudget, bits_left), 0, "bits left in this step"},
    {"bits_total", T_DOUBLE, offsetof(BusBudget, bits_total), 0, "bits carried in the closed steps"},
    {"bits_max", T_DOUBLE, offsetof(BusBudget, bits_max), 0, "most bits carried in one step"},
    {"steps", T_LONGLONG, offsetof(BusBudget, steps), 0, "steps closed"},
    {"frames", T_LONGLONG, offsetof(BusBudget, frames), 0, "frames put on the bus"},
    {NULL}};

PyTypeObject BusBudgetType = {
    TB_TYPE_HEAD(BusBudget, "A bus's bit budget and counts (the base of testbench.can.network._Bus)."),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_new = PyType_GenericNew,
    .tp_members = BusBudget_members,
};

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
   Signals: a frame's signals as TxFrame (tx.c) and RxFrame (rx.c) take them. */

int parse_signals(PyObject *signals, Signal **out, int *n, int rx, int dlc) {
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
