/* frames.c: the bus's frames in the run log, in C.  Python twins: testbench/log/rows.py
   (py_format_frames: the /can/frames JSON of a batch of frames) and testbench/viz/topics.py (the
   /can/signals rows: each frame's signals decoded into a row, decode_frames). */
#include "speedups.h"

/* ---------------------------------------------------------------------------------------------
   Logging */
static const char hexdigits[] = "0123456789abcdef";

/* Decimal digits by hand: the frame log's four sprintf calls a frame were half its cost. */
static char *put_u64(char *w, unsigned long long v) {
    char tmp[20];
    int n = 0;
    do { tmp[n++] = (char)('0' + v % 10); v /= 10; } while (v);
    while (n) *w++ = tmp[--n];
    return w;
}

static char *put_i64(char *w, long long v) {
    if (v < 0) { *w++ = '-'; return put_u64(w, (unsigned long long)(-(v + 1)) + 1); }
    return put_u64(w, (unsigned long long)v);
}

static char *put_seconds(char *w, long long t_ns) {
    /* exact decimal seconds of integer ns, as log._seconds ("%d.%09d") */
    unsigned long long a = t_ns < 0 ? (unsigned long long)(-(t_ns + 1)) + 1 : (unsigned long long)t_ns;
    if (t_ns < 0) *w++ = '-';
    w = put_u64(w, a / 1000000000ull);
    *w++ = '.';
    unsigned long long f = a % 1000000000ull;
    for (int k = 8; k >= 0; k--) { w[k] = (char)('0' + f % 10); f /= 10; }
    return w + 9;
}

#define PUT(w, lit) (memcpy((w), (lit), sizeof(lit) - 1), (w) += sizeof(lit) - 1)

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

PyObject *format_frames(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
    /* format_frames(frames, cache, quote) -> [(t_ns, json bytes), ...]
       frames: (msg, bus name, sender) as the network records them; each becomes the /can/frames
       message {"t":..,"bus":..,"id":..,"dlc":..,"data":"hex","sender":..,"is_extended_id":..,
       "is_fd":..,"bitrate_switch":..,"error_state_indicator":..} with t exact to the ns.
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
        /* the frame's kind: extended id, CAN FD, bit-rate switch, error state indicator */
        static const int flag_slots[4] = {M_EXT, M_FD, M_BRS, M_ESI};
        static const char *const flag_names[4] = {"is_extended_id", "is_fd", "bitrate_switch", "error_state_indicator"};
        int flags[4];
        for (int k = 0; k < 4; k++) {
            PyObject *o = fast ? SLOT(msg, flag_slots[k]) : PyObject_GetAttrString(msg, flag_names[k]);
            flags[k] = o ? PyObject_IsTrue(o) : -1;
            if (!fast) Py_XDECREF(o);
            if (flags[k] < 0) {
                Py_XDECREF(ts); Py_XDECREF(ido); Py_XDECREF(dlco); Py_XDECREF(data);
                if (!PyErr_Occurred()) PyErr_SetString(PyExc_AttributeError, "incomplete can.Message");
                goto fail;
            }
        }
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
        Py_ssize_t need = 260 + PyBytes_GET_SIZE(bus) + PyBytes_GET_SIZE(sender) + 2 * b.len;
        char *p = need <= (Py_ssize_t)sizeof(buf) ? buf : PyMem_Malloc(need);
        if (!p) { PyBuffer_Release(&b); PyErr_NoMemory(); goto fail; }
        char *w = p;
        PUT(w, "{\"t\":");
        w = put_seconds(w, t_ns);
        PUT(w, ",\"bus\":");
        memcpy(w, PyBytes_AS_STRING(bus), PyBytes_GET_SIZE(bus)); w += PyBytes_GET_SIZE(bus);
        PUT(w, ",\"id\":");
        w = put_i64(w, ident);
        PUT(w, ",\"dlc\":");
        w = put_i64(w, dlc);
        PUT(w, ",\"data\":\"");
        const uint8_t *d = b.buf;
        for (Py_ssize_t j = 0; j < b.len; j++) { *w++ = hexdigits[d[j] >> 4]; *w++ = hexdigits[d[j] & 15]; }
        PyBuffer_Release(&b);
        PUT(w, "\",\"sender\":");
        memcpy(w, PyBytes_AS_STRING(sender), PyBytes_GET_SIZE(sender)); w += PyBytes_GET_SIZE(sender);
        if (flags[0]) PUT(w, ",\"is_extended_id\":true"); else PUT(w, ",\"is_extended_id\":false");
        if (flags[1]) PUT(w, ",\"is_fd\":true"); else PUT(w, ",\"is_fd\":false");
        if (flags[2]) PUT(w, ",\"bitrate_switch\":true"); else PUT(w, ",\"bitrate_switch\":false");
        if (flags[3]) PUT(w, ",\"error_state_indicator\":true"); else PUT(w, ",\"error_state_indicator\":false");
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

/* decode_frames(frames, decoders, templates, block) -> (templates, log_times, left): the frames
   (msg, bus, sender) the network put on its buses, each decoded into the next row of block by
   its RxFrame (decoders: {id: RxFrame}), the row's template that of templates[(id, bus, sender)]
   and its log time the frame's (a RowBatch of those makes the /can/signals messages); a frame failing
   its checksum is left out; a frame this cannot finish (no decoder or template yet, not a plain
   message of its length) is in left as (its index in frames, the rows before it), for the
   Python twin.  The block has a row a frame at least. */
PyObject *decode_frames(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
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
   The frames of a batch as bytes, for the log's child process (testbench/log/child.py: the
   child makes their messages).  Python twins: testbench/log/child.py (py_pack_frames,
   py_unpack_frames).  A frame is a record
     <d timestamp><I arbitration id><i dlc><B flags><H bus><H sender><H data length> data
   little-endian, flags bit 0 extended id, 1 CAN FD, 2 bit-rate switch, 3 error state indicator,
   4 remote, 5 error frame, 6 rx; bus and sender index the names (each name once, in the order
   first met). */
#define FRAME_HEAD 23
static const char *const pack_flag_names[7] = {"is_extended_id", "is_fd", "bitrate_switch", "error_state_indicator",
                                               "is_remote_frame", "is_error_frame", "is_rx"};
static const int pack_flag_slots[7] = {M_EXT, M_FD, M_BRS, M_ESI, M_REMOTE, M_ERROR, M_RX};

static PyObject *frame_field(PyObject *msg, int fast, int slot, const char *name) {
    /* a new reference to one of can.Message's fields, or NULL with an error */
    if (fast) {
        PyObject *o = SLOT(msg, slot);
        if (!o) PyErr_Format(PyExc_AttributeError, "incomplete can.Message: no %s", name);
        Py_XINCREF(o);
        return o;
    }
    return PyObject_GetAttrString(msg, name);
}

static long name_index(PyObject *names, PyObject *index, PyObject *s) {
    if (!PyUnicode_Check(s)) { PyErr_SetString(PyExc_TypeError, "pack_frames: a bus or sender name is a str"); return -1; }
    PyObject *at = PyDict_GetItemWithError(index, s);
    if (at) return PyLong_AsLong(at);
    if (PyErr_Occurred()) return -1;
    Py_ssize_t n = PyList_GET_SIZE(names);
    if (n > 0xffff) { PyErr_SetString(PyExc_ValueError, "pack_frames: more than 65536 names"); return -1; }
    PyObject *k = PyLong_FromSsize_t(n);
    if (!k) return -1;
    int rc = PyDict_SetItem(index, s, k);
    Py_DECREF(k);
    if (rc < 0 || PyList_Append(names, s) < 0) return -1;
    return (long)n;
}

PyObject *pack_frames(PyObject *self, PyObject *frames) {
    (void)self;  /* (the C-API signature's) */
    /* pack_frames(frames) -> (bytes, names): frames the (msg, bus, sender) the network took */
    if (!PyList_Check(frames)) { PyErr_SetString(PyExc_TypeError, "pack_frames: a list of frames"); return NULL; }
    Py_ssize_t n = PyList_GET_SIZE(frames);
    PyObject *names = PyList_New(0), *index = PyDict_New(), *out = NULL;
    char *buf = NULL;
    Py_ssize_t cap = n * (FRAME_HEAD + 8) + 64, len = 0;
    if (!names || !index) goto fail;
    buf = PyMem_Malloc(cap);
    if (!buf) { PyErr_NoMemory(); goto fail; }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *entry = PyList_GET_ITEM(frames, i);
        if (!PyTuple_Check(entry) || PyTuple_GET_SIZE(entry) != 3) {
            PyErr_Format(PyExc_TypeError, "pack_frames: frame %zd is not (msg, bus, sender)", i);
            goto fail;
        }
        PyObject *msg = PyTuple_GET_ITEM(entry, 0);
        int fast = message_type && Py_IS_TYPE(msg, message_type);
        long bus = name_index(names, index, PyTuple_GET_ITEM(entry, 1));
        if (bus < 0) goto fail;
        long sender = name_index(names, index, PyTuple_GET_ITEM(entry, 2));
        if (sender < 0) goto fail;
        unsigned flags = 0;
        for (int k = 0; k < 7; k++) {
            PyObject *o = frame_field(msg, fast, pack_flag_slots[k], pack_flag_names[k]);
            int on = o ? PyObject_IsTrue(o) : -1;
            Py_XDECREF(o);
            if (on < 0) goto fail;
            flags |= (unsigned)on << k;
        }
        PyObject *ts = frame_field(msg, fast, M_TIMESTAMP, "timestamp");
        if (!ts) goto fail;
        double stamp = PyFloat_AsDouble(ts);
        Py_DECREF(ts);
        if (stamp == -1.0 && PyErr_Occurred()) goto fail;
        PyObject *ido = frame_field(msg, fast, M_ID, "arbitration_id");
        if (!ido) goto fail;
        long long ident = PyLong_AsLongLong(ido);
        Py_DECREF(ido);
        PyObject *dlco = frame_field(msg, fast, M_DLC, "dlc");
        if (!dlco) goto fail;
        long long dlc = PyLong_AsLongLong(dlco);
        Py_DECREF(dlco);
        if (PyErr_Occurred()) goto fail;
        if (ident < 0 || ident > 0xffffffffLL || dlc < INT32_MIN || dlc > INT32_MAX) {
            PyErr_Format(PyExc_ValueError, "pack_frames: frame %zd: id %lld or dlc %lld out of range", i, ident, dlc);
            goto fail;
        }
        PyObject *data = frame_field(msg, fast, M_DATA, "data");
        if (!data) goto fail;
        Py_buffer b;
        int got = PyObject_GetBuffer(data, &b, PyBUF_SIMPLE);
        Py_DECREF(data);
        if (got < 0) goto fail;
        if (b.len > 0xffff) {
            PyBuffer_Release(&b);
            PyErr_Format(PyExc_ValueError, "pack_frames: frame %zd: %zd bytes of data", i, b.len);
            goto fail;
        }
        if (len + FRAME_HEAD + b.len > cap) {
            Py_ssize_t grown = 2 * (len + FRAME_HEAD + b.len);
            char *p = PyMem_Realloc(buf, grown);
            if (!p) { PyBuffer_Release(&b); PyErr_NoMemory(); goto fail; }
            buf = p, cap = grown;
        }
        char *w = buf + len;
        uint32_t id32 = (uint32_t)ident;
        int32_t dlc32 = (int32_t)dlc;
        uint16_t bus16 = (uint16_t)bus, sender16 = (uint16_t)sender, n16 = (uint16_t)b.len;
        uint8_t f8 = (uint8_t)flags;
        /* (x86 and ARM Linux are little-endian: the records are the host's bytes) */
        memcpy(w, &stamp, 8); memcpy(w + 8, &id32, 4); memcpy(w + 12, &dlc32, 4); w[16] = (char)f8;
        memcpy(w + 17, &bus16, 2); memcpy(w + 19, &sender16, 2); memcpy(w + 21, &n16, 2);
        memcpy(w + FRAME_HEAD, b.buf, b.len);
        len += FRAME_HEAD + b.len;
        PyBuffer_Release(&b);
    }
    {
        PyObject *bytes = PyBytes_FromStringAndSize(buf, len);
        PyObject *tuple = bytes ? PyList_AsTuple(names) : NULL;
        if (tuple) out = PyTuple_Pack(2, bytes, tuple);
        Py_XDECREF(bytes);
        Py_XDECREF(tuple);
    }
fail:
    PyMem_Free(buf);
    Py_XDECREF(names);
    Py_XDECREF(index);
    return out;
}

PyObject *unpack_frames(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
    /* unpack_frames(data, names) -> [(can.Message, bus, sender)]: pack_frames' inverse */
    Py_buffer b;
    PyObject *names;
    if (!configured) { PyErr_SetString(PyExc_RuntimeError, "_speedups.configure() first"); return NULL; }
    if (!PyArg_ParseTuple(args, "y*O!", &b, &PyTuple_Type, &names)) return NULL;
    PyObject *out = PyList_New(0);
    const char *r = b.buf, *end = (const char *)b.buf + b.len;
    Py_ssize_t nnames = PyTuple_GET_SIZE(names);
    if (!out) goto fail;
    while (r < end) {
        double stamp;
        uint32_t id32;
        int32_t dlc32;
        uint16_t bus16, sender16, n16;
        if (end - r < FRAME_HEAD) goto bad;
        memcpy(&stamp, r, 8); memcpy(&id32, r + 8, 4); memcpy(&dlc32, r + 12, 4);
        uint8_t flags = (uint8_t)r[16];
        memcpy(&bus16, r + 17, 2); memcpy(&sender16, r + 19, 2); memcpy(&n16, r + 21, 2);
        if (end - r - FRAME_HEAD < n16 || bus16 >= nnames || sender16 >= nnames) goto bad;
        PyObject *bus = PyTuple_GET_ITEM(names, bus16), *sender = PyTuple_GET_ITEM(names, sender16);
        PyObject *data = PyByteArray_FromStringAndSize(r + FRAME_HEAD, n16);
        PyObject *ts = data ? PyFloat_FromDouble(stamp) : NULL;
        PyObject *ident = ts ? PyLong_FromUnsignedLong(id32) : NULL;
        PyObject *dlc = ident ? PyLong_FromLong(dlc32) : NULL;
        PyObject *msg = NULL;
        if (dlc) {
            msg = new_message(ts, ident, flags & 1, data, dlc, Py_None, (flags >> 1) & 1); /* (steals data) */
            data = NULL;
        }
        Py_XDECREF(data); Py_XDECREF(ts); Py_XDECREF(ident); Py_XDECREF(dlc);
        if (!msg) goto fail;
        /* new_message's defaults (bit-rate switch as is_fd, the rest false) set from the flags */
        for (int k = 0; k < 7; k++) {
            PyObject **p = (PyObject **)((char *)msg + slot_offset[pack_flag_slots[k]]);
            PyObject *v = (flags >> k) & 1 ? Py_True : Py_False, *old = *p;
            Py_INCREF(v);
            *p = v;
            Py_XDECREF(old);
        }
        PyObject *item = PyTuple_Pack(3, msg, bus, sender);
        Py_DECREF(msg);
        if (!item) goto fail;
        int rc = PyList_Append(out, item);
        Py_DECREF(item);
        if (rc < 0) goto fail;
        r += FRAME_HEAD + n16;
    }
    PyBuffer_Release(&b);
    return out;
bad:
    PyErr_Format(PyExc_ValueError, "unpack_frames: a damaged record at byte %zd", (Py_ssize_t)(r - (const char *)b.buf));
fail:
    PyBuffer_Release(&b);
    Py_XDECREF(out);
    return NULL;
}
