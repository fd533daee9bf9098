/* reading.c: a log read back.  Python twin: testbench/log/columns.py (py_parse_rows: each message
   through orjson, as every reader of a log did).

   parse_rows(messages, layout, out): the JSON rows of one topic ({"t":..,"q":[..],"v":[..],..},
   as the writer lays them out) parsed straight into a float64 array, without a Python object a
   number.  A log of the full-length PUMA experiments holds 200,001 such rows; building their
   dicts was most of the time any reader of it took.

   It takes only the plain form: the layout's keys in its order and no other, each value a number
   (or null, read as NaN) or an array of exactly its width of them, JSON whitespace anywhere,
   a key without escapes, a number by the JSON grammar.  Anything else (another order, an extra
   key, a string, a 20-digit integer, a number beyond a double's range) returns False, and the
   caller reads the messages as JSON: the C path never refuses what JSON reads, nor reads what
   it would refuse.  Numbers are converted by a correctly rounded strtod in the "C" locale
   (c_strtod below), so each is the double orjson and json give. */
#include "speedups.h"
#include <locale.h>
#if defined(__APPLE__)
#include <xlocale.h>
#endif

/* The C library's strtod in the "C" locale: correctly rounded (glibc, musl and macOS alike) and
   three times CPython's PyOS_string_to_double (a David Gay strtod with its bignum steps), which
   stays the choice where no strtod_l is known. */
static double py_strtod(const char *s, char **stop) {
    double v = PyOS_string_to_double(s, stop, NULL);
    if (v == -1.0 && PyErr_Occurred()) PyErr_Clear(), *stop = (char *)s; /* (not a number: declined) */
    return v;
}

#if defined(__GLIBC__) || defined(__APPLE__)
static locale_t c_locale;
static double c_strtod(const char *s, char **stop) {
    if (!c_locale) c_locale = newlocale(LC_ALL_MASK, "C", (locale_t)0);
    return c_locale ? strtod_l(s, stop, c_locale) : py_strtod(s, stop);
}
#else
#define c_strtod py_strtod
#endif

static inline const char *skip_ws(const char *p, const char *end) {
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r')) p++;
    return p;
}

/* One JSON number or null at p (already past whitespace): its value into *x, the end returned,
   or NULL where it is not one this path takes. */
static const char *number_at(const char *p, const char *end, double *x) {
    if (end - p >= 4 && memcmp(p, "null", 4) == 0) {
        *x = NAN;
        return p + 4;
    }
    const char *s = p;
    int digits = 0, fraction = 0, exponent = 0;
    if (p < end && *p == '-') p++;
    if (p < end && *p == '0') {
        p++;
        digits = 1;
    } else {
        while (p < end && *p >= '0' && *p <= '9') p++, digits++;
        if (!digits) return NULL;
    }
    if (p < end && *p == '.') {
        p++;
        while (p < end && *p >= '0' && *p <= '9') p++, fraction++;
        if (!fraction) return NULL;
    }
    if (p < end && (*p == 'e' || *p == 'E')) {
        p++;
        if (p < end && (*p == '+' || *p == '-')) p++;
        while (p < end && *p >= '0' && *p <= '9') p++, exponent++;
        if (!exponent) return NULL;
    }
    if (!fraction && !exponent && digits > 18) return NULL; /* (an integer beyond 64 bits: JSON's readers differ) */
    /* (the bytes after a number are never part of one: strtod stops where the grammar did) */
    char *stop;
    double v = c_strtod(s, &stop);
    if (stop != p || !isfinite(v)) return NULL; /* (1e999: read as JSON, whatever it makes of it) */
    *x = v;
    return p;
}

typedef struct {
    const char *key;
    Py_ssize_t len, width; /* width 0: a number */
} Field;

/* One message into row (its width doubles); 1: read, 0: not the plain form. */
static int parse_row(const char *p, const char *end, const Field *fields, Py_ssize_t nfields, double *row) {
    p = skip_ws(p, end);
    if (p >= end || *p++ != '{') return 0;
    for (Py_ssize_t k = 0; k < nfields; k++) {
        const Field *f = &fields[k];
        p = skip_ws(p, end);
        if (k && (p >= end || *p++ != ',')) return 0;
        p = skip_ws(p, end);
        if (end - p < f->len + 2 || *p != '"' || memcmp(p + 1, f->key, (size_t)f->len) != 0 || p[f->len + 1] != '"')
            return 0;
        p = skip_ws(p + f->len + 2, end);
        if (p >= end || *p++ != ':') return 0;
        p = skip_ws(p, end);
        if (f->width == 0) {
            if (!(p = number_at(p, end, row++))) return 0;
            continue;
        }
        if (p >= end || *p++ != '[') return 0;
        for (Py_ssize_t i = 0; i < f->width; i++) {
            p = skip_ws(p, end);
            if (i && (p >= end || *p++ != ',')) return 0;
            p = skip_ws(p, end);
            if (!(p = number_at(p, end, row++))) return 0;
        }
        p = skip_ws(p, end);
        if (p >= end || *p++ != ']') return 0;
    }
    p = skip_ws(p, end);
    if (p >= end || *p++ != '}') return 0;
    return skip_ws(p, end) == end;
}

PyObject *parse_rows(PyObject *self, PyObject *args) {
    (void)self;  /* (the C-API signature's) */
    /* parse_rows(messages, layout, out) -> bool
       messages: [(log time ns, JSON bytes), ...]; layout: ((key bytes, width), ...), width 0 a
       number, else an array of that many; out: a writable C-contiguous float64 array of
       len(messages) rows of the layout's total width.  True: every row read into out. */
    PyObject *messages, *layout, *target;
    if (!PyArg_ParseTuple(args, "O!O!O", &PyList_Type, &messages, &PyTuple_Type, &layout, &target)) return NULL;
    Py_ssize_t nfields = PyTuple_GET_SIZE(layout), width = 0;
    Field *fields = PyMem_Calloc(nfields ? (size_t)nfields : 1, sizeof(Field));
    if (!fields) return PyErr_NoMemory();
    for (Py_ssize_t k = 0; k < nfields; k++) {
        PyObject *entry = PyTuple_GET_ITEM(layout, k);
        if (!PyTuple_Check(entry) || PyTuple_GET_SIZE(entry) != 2 || !PyBytes_Check(PyTuple_GET_ITEM(entry, 0)) ||
            !PyLong_Check(PyTuple_GET_ITEM(entry, 1))) {
            PyMem_Free(fields);
            PyErr_SetString(PyExc_TypeError, "parse_rows: layout entries are (key bytes, width int)");
            return NULL;
        }
        PyObject *key = PyTuple_GET_ITEM(entry, 0); /* (the layout holds it for the call) */
        Py_ssize_t w = PyLong_AsSsize_t(PyTuple_GET_ITEM(entry, 1));
        if (w < 0) {
            PyMem_Free(fields);
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "parse_rows: a negative width");
            return NULL;
        }
        fields[k] = (Field){PyBytes_AS_STRING(key), PyBytes_GET_SIZE(key), w};
        width += w ? w : 1;
    }
    Py_buffer out;
    if (PyObject_GetBuffer(target, &out, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyMem_Free(fields);
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(messages);
    if (out.itemsize != (Py_ssize_t)sizeof(double) || !out.format || strcmp(out.format, "d") != 0 ||
        out.len != n * width * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(&out);
        PyMem_Free(fields);
        PyErr_SetString(PyExc_ValueError, "parse_rows: out is not a float64 array of len(messages) x the layout's width");
        return NULL;
    }
    double *row = (double *)out.buf;
    int ok = 1;
    for (Py_ssize_t i = 0; i < n && ok; i++, row += width) {
        PyObject *item = PyList_GET_ITEM(messages, i);
        PyObject *data = PyTuple_Check(item) && PyTuple_GET_SIZE(item) == 2 ? PyTuple_GET_ITEM(item, 1) : NULL;
        if (!data || !PyBytes_Check(data)) {
            ok = 0;
            break;
        }
        const char *p = PyBytes_AS_STRING(data);
        ok = parse_row(p, p + PyBytes_GET_SIZE(data), fields, nfields, row);
    }
    PyBuffer_Release(&out);
    PyMem_Free(fields);
    return PyBool_FromLong(ok);
}
