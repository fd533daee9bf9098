/* rows.c: the per-step topics of the run log, in C.  Python twins: testbench/log/logger.py
   (McapLogger's per-step topics), testbench/log/rows.py (JsonRows), testbench/log/writer.py
   (Message records and the message index): snapshot, RowTemplate, RowCells, RowBatch and
   pack_messages.  The frames' topics are frames.c's. */
#include "speedups.h"

/* ---------------------------------------------------------------------------------------------
   Per-step JSON topics, batched (log._JsonRows).  Each step, snapshot() copies the signals the
   topics log into one row of a float64 block: [t (s), t - h (s), k, then each source buffer
   whole].  Every batch, orjson writes the block's rows in one call ("[[..],[..]]", numbers as it
   writes them one message at a time), RowCells finds its cells, and a RowBatch a topic fills them
   into its template (literal JSON pieces and runs of cells): pack_messages writes those messages
   straight into the chunk. */
PyObject *snapshot(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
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

/* the pieces point into the tuple's bytes: cleared, none are left to write (n 0) */
TB_GC_HOLDS_GUARDED(RowTemplate, n, pieces)
TB_GC_DEALLOC_OWNING(RowTemplate, piece)

static int RowTemplate_init(RowTemplate *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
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

PyTypeObject RowTemplateType = {
    TB_GC_TYPE(RowTemplate, "RowTemplate(pieces): a message template for RowBatch (see the source)."),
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

/* the cells are offsets into the text: cleared, no row is left (nrows 0) */
TB_GC_HOLDS_GUARDED(RowCells, nrows, text)
TB_GC_DEALLOC_OWNING(RowCells, cell)

static int RowCells_init(RowCells *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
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

PyTypeObject RowCellsType = {
    TB_GC_TYPE(RowCells, "RowCells(text, width): orjson's text of a 2-D array, cut into its cells."),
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

/* cleared, an empty sequence from now on (n 0) */
TB_GC_HOLDS_GUARDED(RowBatch, n, cells, tmpl, times)
TB_GC_DEALLOC_OWNING(RowBatch, rows)

static int RowBatch_init(RowBatch *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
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

PyTypeObject RowBatchType = {
    TB_GC_TYPE(RowBatch, "RowBatch(cells, template, rows, log_times): messages (log_time, json) made from rows on demand."),
    .tp_as_sequence = &RowBatch_as_sequence,
};

PyObject *pack_messages(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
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
