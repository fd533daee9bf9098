/* udp.c: a process's shared bus on testbench's udp transport, in C.  Python twin:
   testbench/can/port.py (PyUdpPort), over testbench/can/udp.py's datagram format.

   UdpPort does in two calls a step what the shared bus (testbench/can/shared.py) did per frame:
   pump(stamp, timeout) takes every datagram waiting (ppoll for the first, up to timeout, then
   recvmmsg until none is left, the GIL released while it waits), drops those of no peer (counted
   by source in the foreign dict), and hands each frame to the local queues its ID is routed to,
   with the bus bits it took and the log's record; send(msg, own) queues a frame for the peers and
   loops it back to the local queues but its sender's own; flush() sends what was queued as one
   datagram to each peer, all peers in one sendmmsg (outbox.c: held for a peer that reads only at
   every n-th step, flush(step)).  A PortSender(port, own) is the send callable
   a C TxFrame delivers to directly (can.c deliver). */
#include "speedups.h"
#include <errno.h>
#include <poll.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <time.h>

#define UDP_HEAD 14        /* <dIBB: timestamp, arbitration id, flags, length */
#define UDP_SLOTS 32       /* datagrams one recvmmsg takes */
enum { F_EXT = 1, F_RTR = 2, F_ERR = 4, F_FD = 8, F_BRS = 16, F_ESI = 32 };
#define FOREIGN_SOURCES 32 /* sources counted apart (udp.py's UdpBus.FOREIGN_SOURCES) */

typedef struct {
    PyObject_HEAD
    int fd;
    Outbox outbox;      /* the peers and what goes to them (outbox.c) */
    PyObject *table;    /* dict: id -> (queues received, queues looped back to, bus index, bits, sender) */
    PyObject *every;    /* list of the lists that take every frame */
    PyObject *frames;   /* list: the log's (msg, channel, sender) records */
    PyObject *heard;    /* set of the IDs received */
    PyObject *foreign;  /* dict "HOST:PORT" -> datagrams dropped */
    PyObject *accept;   /* frozenset of IDs, or NULL: every frame */
    PyObject *channel;  /* str: the channel received messages carry */
    PyObject *on_unknown; /* on_unknown(msg): a frame of an ID the table lacks (Python finishes it) */
    Py_buffer bits;     /* float64 per bus: the bits each carried */
    int have_bits;
    long long received, sent, malformed, foreign_total, datagrams_in;
    double pumped_at;   /* the stamp of the last pump: a step's nodes after the first take their queues only */
    uint8_t *in;        /* UDP_SLOTS datagrams of UDP_DATAGRAM bytes */
} UdpPort;

typedef struct {
    PyObject_HEAD
    UdpPort *port;
    PyObject *own;  /* the sender's own queue (a list), or None */
} PortSender;

PyTypeObject UdpPortType;
PyTypeObject PortSenderType;

static int UdpPort_traverse(UdpPort *self, visitproc visit, void *arg) {
    TB_VISIT(self->table, self->every, self->frames, self->heard, self->foreign, self->accept, self->channel,
             self->on_unknown);
    TB_VISIT_BUFFER(self->bits, self->have_bits);
    return 0;
}

static int UdpPort_clear(UdpPort *self) {
    TB_CLEAR(self->table, self->every, self->frames, self->heard, self->foreign, self->accept, self->channel,
             self->on_unknown);
    tb_release_buffer(&self->bits, &self->have_bits);
    return 0;
}

/* (its own memory: the outbox's, outbox.c, and the datagrams' slots) */
static void UdpPort_dealloc(UdpPort *self) {
    PyObject_GC_UnTrack(self);
    UdpPort_clear(self);
    outbox_free(&self->outbox);
    PyMem_Free(self->in);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int UdpPort_init(UdpPort *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    /* UdpPort(fd, peers, channel, table, every, frames, bits, heard, foreign, accept | None, on_unknown):
       peers a sequence of (IPv4 address, port) */
    int fd;
    PyObject *peers, *channel, *table, *every, *frames, *bits, *heard, *foreign, *accept, *on_unknown;
    if (!PyArg_ParseTuple(args, "iOUO!O!O!OO!O!OO", &fd, &peers, &channel, &PyDict_Type, &table, &PyList_Type, &every,
                          &PyList_Type, &frames, &bits, &PySet_Type, &heard, &PyDict_Type, &foreign, &accept,
                          &on_unknown))
        return -1;
    UdpPort_clear(self);
    if (fd < 0) { PyErr_SetString(PyExc_ValueError, "UdpPort: a closed socket"); return -1; }
    PyObject *seq = PySequence_Fast(peers, "UdpPort: peers must be a sequence of (address, port)");
    if (!seq) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n < 1 || n > UDP_MAX_PEERS) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "UdpPort: 1 to %d peers, got %zd", UDP_MAX_PEERS, n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        const char *host;
        int port;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, i), "si", &host, &port)) { Py_DECREF(seq); return -1; }
        struct sockaddr_in *a = &self->outbox.peers[i];
        memset(a, 0, sizeof *a);
        a->sin_family = AF_INET;
        a->sin_port = htons((uint16_t)port);
        if (port < 0 || port > 65535 || inet_pton(AF_INET, host, &a->sin_addr) != 1) {
            Py_DECREF(seq);
            PyErr_Format(PyExc_ValueError, "UdpPort: peer %s:%d is no IPv4 address and port", host, port);
            return -1;
        }
    }
    Py_DECREF(seq);
    self->outbox.npeers = (int)n;
    if (PyObject_GetBuffer(bits, &self->bits, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) return -1;
    self->have_bits = 1;
    if (self->bits.itemsize != 8 || !self->bits.format || strcmp(self->bits.format, "d") != 0) {
        PyErr_SetString(PyExc_TypeError, "UdpPort: bits must be a float64 array");
        return -1;
    }
    self->fd = fd;
    self->table = Py_NewRef(table);
    self->every = Py_NewRef(every);
    self->frames = Py_NewRef(frames);
    self->heard = Py_NewRef(heard);
    self->foreign = Py_NewRef(foreign);
    if (accept != Py_None && !PyFrozenSet_Check(accept)) { PyErr_SetString(PyExc_TypeError, "UdpPort: accept: a frozenset or None"); return -1; }
    self->accept = accept == Py_None ? NULL : Py_NewRef(accept);
    self->channel = Py_NewRef(channel);
    self->on_unknown = Py_NewRef(on_unknown);
    if (outbox_init(&self->outbox) < 0) return -1;
    if (!self->in && !(self->in = PyMem_Malloc((size_t)UDP_SLOTS * UDP_DATAGRAM))) { PyErr_NoMemory(); return -1; }
    self->pumped_at = -1.0;
    return 0;
}

/* a table entry (received queues, looped-back queues, bus index, bits, sender), checked: 1, or 0
   with no error for an ID the table lacks */
static int route_of(UdpPort *self, PyObject *ident, PyObject **rx, PyObject **loop, long *bus, double *bits,
                    PyObject **sender) {
    PyObject *e = PyDict_GetItemWithError(self->table, ident); /* borrowed */
    if (!e) return PyErr_Occurred() ? -1 : 0;
    if (!PyTuple_Check(e) || PyTuple_GET_SIZE(e) != 5 || !PyTuple_Check(PyTuple_GET_ITEM(e, 0)) ||
        !PyTuple_Check(PyTuple_GET_ITEM(e, 1))) {
        PyErr_SetString(PyExc_TypeError, "UdpPort: a table entry is (queues, queues, bus, bits, sender)");
        return -1;
    }
    *rx = PyTuple_GET_ITEM(e, 0);
    *loop = PyTuple_GET_ITEM(e, 1);
    for (int k = 0; k < 2; k++)
        for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(k ? *loop : *rx); i++)
            if (!PyList_CheckExact(PyTuple_GET_ITEM(k ? *loop : *rx, i))) {
                PyErr_SetString(PyExc_TypeError, "UdpPort: queues are lists");
                return -1;
            }
    *bus = PyLong_AsLong(PyTuple_GET_ITEM(e, 2));
    *bits = PyFloat_AsDouble(PyTuple_GET_ITEM(e, 3));
    *sender = PyTuple_GET_ITEM(e, 4);
    if (PyErr_Occurred()) return -1;
    return 1;
}

static inline void add_bits(UdpPort *self, long bus, double bits) {
    if (bus >= 0 && bus < self->bits.len / 8) ((double *)self->bits.buf)[bus] += bits;
}

/* msg to every list of queues but own, then to every list of self->every but own */
static int loop_back(UdpPort *self, PyObject *queues, PyObject *msg, PyObject *own) {
    for (Py_ssize_t i = 0; queues && i < PyTuple_GET_SIZE(queues); i++) {
        PyObject *q = PyTuple_GET_ITEM(queues, i);
        if (q != own && PyList_Append(q, msg) < 0) return -1;
    }
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(self->every); i++) {
        PyObject *q = PyList_GET_ITEM(self->every, i);
        if (!PyList_CheckExact(q)) { PyErr_SetString(PyExc_TypeError, "UdpPort: every: lists"); return -1; }
        if (q != own && PyList_Append(q, msg) < 0) return -1;
    }
    return 0;
}

static double stamp_of(PyObject *msg) {
    PyObject *t = SLOT(msg, M_TIMESTAMP);
    return t ? PyFloat_AsDouble(t) : 0.0;
}

static int truthy(PyObject *msg, int k) {
    PyObject *v = SLOT(msg, k);
    return v ? PyObject_IsTrue(v) : 0;
}

/* one frame into the outbox (flushed first if it has no room), looped back, counted */
static int port_send(UdpPort *self, PyObject *msg, PyObject *own, int account) {
    if (!message_type || !PyObject_TypeCheck(msg, message_type)) {
        PyErr_SetString(PyExc_TypeError, "UdpPort.send: a can.Message");
        return -1;
    }
    PyObject *data = SLOT(msg, M_DATA), *ident = SLOT(msg, M_ID);
    Py_buffer b;
    if (!data || !ident || PyObject_GetBuffer(data, &b, PyBUF_SIMPLE) < 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "UdpPort.send: a message without data or ID");
        return -1;
    }
    if (b.len > 64) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "UdpPort.send: more than 64 data bytes");
        return -1;
    }
    unsigned long id = PyLong_AsUnsignedLong(ident);
    double t = stamp_of(msg);
    int flags = (truthy(msg, M_EXT) ? F_EXT : 0) | (truthy(msg, M_REMOTE) ? F_RTR : 0) |
                (truthy(msg, M_ERROR) ? F_ERR : 0) | (truthy(msg, M_FD) ? F_FD : 0) |
                (truthy(msg, M_BRS) ? F_BRS : 0) | (truthy(msg, M_ESI) ? F_ESI : 0);
    if (PyErr_Occurred()) { PyBuffer_Release(&b); return -1; }
    Outbox *o = &self->outbox;
    if (o->out_len + UDP_HEAD + (size_t)b.len > UDP_DATAGRAM && outbox_flush(o, self->fd) < 0) { PyBuffer_Release(&b); return -1; }
    uint8_t *p = o->out + o->out_len;
    uint32_t id32 = (uint32_t)id;
    memcpy(p, &t, 8); /* (little-endian host: the format's byte order; setup.py builds for x86-64 and arm64) */
    memcpy(p + 8, &id32, 4);
    p[12] = (uint8_t)flags;
    p[13] = (uint8_t)b.len;
    memcpy(p + UDP_HEAD, b.buf, (size_t)b.len);
    o->out_len += UDP_HEAD + (size_t)b.len;
    PyBuffer_Release(&b);
    if (!account) return 0;
    self->sent += 1;
    PyObject *rx, *loop = NULL, *sender;
    long bus;
    double bits;
    int found = route_of(self, ident, &rx, &loop, &bus, &bits, &sender);
    if (found < 0) return -1;
    if (found) add_bits(self, bus, bits);
    return loop_back(self, found ? loop : NULL, msg, own);
}

/* a received record as a can.Message, as udp.py's _decode makes it (is_rx, the port's channel,
   the flags), stamped with the simulated time of the step it arrived before */
static PyObject *received_message(UdpPort *self, PyObject *stamp, uint32_t id, int flags, const uint8_t *d, int n) {
    PyObject *ident = PyLong_FromUnsignedLong(id), *dlc = PyLong_FromLong(n);
    /* (a remote frame carries no data, whatever its record holds: python-can's Message empties
       it, and a receiver must not read a request as the frame it asks for) */
    PyObject *data = PyByteArray_FromStringAndSize((const char *)d, (flags & F_RTR) ? 0 : n);
    if (!ident || !dlc || !data) { Py_XDECREF(ident); Py_XDECREF(dlc); Py_XDECREF(data); return NULL; }
    PyObject *m = new_message(stamp, ident, flags & F_EXT, data, dlc, self->channel, flags & F_FD); /* (steals data) */
    Py_DECREF(ident);
    Py_DECREF(dlc);
    if (!m) return NULL;
    SLOT(m, M_RX) = (Py_DECREF(SLOT(m, M_RX)), Py_NewRef(Py_True));
    if (flags & F_RTR) SLOT(m, M_REMOTE) = (Py_DECREF(SLOT(m, M_REMOTE)), Py_NewRef(Py_True));
    if (flags & F_ERR) SLOT(m, M_ERROR) = (Py_DECREF(SLOT(m, M_ERROR)), Py_NewRef(Py_True));
    PyObject *brs = (flags & F_BRS) ? Py_True : Py_False, *esi = (flags & F_ESI) ? Py_True : Py_False;
    SLOT(m, M_BRS) = (Py_DECREF(SLOT(m, M_BRS)), Py_NewRef(brs));
    SLOT(m, M_ESI) = (Py_DECREF(SLOT(m, M_ESI)), Py_NewRef(esi));
    return m;
}

static int count_foreign(UdpPort *self, const struct sockaddr_in *a) {
    char host[INET_ADDRSTRLEN];
    if (!inet_ntop(AF_INET, &a->sin_addr, host, sizeof host)) strcpy(host, "?");
    PyObject *key = PyUnicode_FromFormat("%s:%u", host, (unsigned)ntohs(a->sin_port));
    if (!key) return -1;
    int has = PyDict_Contains(self->foreign, key);
    if (has < 0) { Py_DECREF(key); return -1; }
    if (!has && PyDict_GET_SIZE(self->foreign) >= FOREIGN_SOURCES) {
        Py_SETREF(key, PyUnicode_FromString("other"));
        if (!key) return -1;
    }
    PyObject *old = PyDict_GetItemWithError(self->foreign, key); /* borrowed */
    long long n = old ? PyLong_AsLongLong(old) : 0;
    PyObject *v = PyLong_FromLongLong(n + 1);
    int rc = v ? PyDict_SetItem(self->foreign, key, v) : -1;
    Py_XDECREF(v);
    Py_DECREF(key);
    self->foreign_total += 1;
    return rc;
}

static int is_peer(UdpPort *self, const struct sockaddr_in *a) {
    const Outbox *o = &self->outbox;
    for (int i = 0; i < o->npeers; i++)
        if (o->peers[i].sin_addr.s_addr == a->sin_addr.s_addr && o->peers[i].sin_port == a->sin_port) return 1;
    return 0;
}

/* the frames of one datagram from a peer; a malformed record drops it and the rest of its datagram */
static long take_datagram(UdpPort *self, const uint8_t *d, size_t len, PyObject *stamp) {
    long taken = 0;
    size_t off = 0;
    if (len < UDP_HEAD) { self->malformed += 1; return 0; }
    while (off < len) {
        if (len - off < UDP_HEAD) { self->malformed += 1; break; }
        uint32_t id;
        memcpy(&id, d + off + 8, 4);
        int flags = d[off + 12], n = d[off + 13];
        if (n > 64 || len - off - UDP_HEAD < (size_t)n) { self->malformed += 1; break; }
        const uint8_t *payload = d + off + UDP_HEAD;
        off += UDP_HEAD + (size_t)n;
        PyObject *ident = PyLong_FromUnsignedLong(id);
        if (!ident) return -1;
        if (self->accept) {
            int ok = PySet_Contains(self->accept, ident);
            if (ok <= 0) { Py_DECREF(ident); if (ok < 0) return -1; continue; }
        }
        PyObject *msg = received_message(self, stamp, id, flags, payload, n);
        if (!msg) { Py_DECREF(ident); return -1; }
        self->received += 1;
        taken += 1;
        int rc = PySet_Add(self->heard, ident);
        PyObject *queues = NULL, *loop, *sender;
        long bus;
        double bits;
        int found = rc < 0 ? -1 : route_of(self, ident, &queues, &loop, &bus, &bits, &sender);
        Py_DECREF(ident);
        if (found < 0) { Py_DECREF(msg); return -1; }
        if (!found) { /* a frame of no DBC: Python counts its bits and logs it */
            PyObject *r = PyObject_CallOneArg(self->on_unknown, msg);
            Py_DECREF(msg);
            if (!r) return -1;
            Py_DECREF(r);
            continue;
        }
        add_bits(self, bus, bits);
        PyObject *entry = PyTuple_Pack(3, msg, self->channel, sender);
        if (!entry || PyList_Append(self->frames, entry) < 0 || loop_back(self, queues, msg, NULL) < 0) {
            Py_XDECREF(entry);
            Py_DECREF(msg);
            return -1;
        }
        Py_DECREF(entry);
        Py_DECREF(msg);
    }
    return taken;
}

/* wait up to timeout_ns for a datagram (the GIL released): 1 readable, 0 not, -1 error */
static int wait_readable(int fd, long long timeout_ns) {
    struct pollfd p = {.fd = fd, .events = POLLIN};
    struct timespec ts = {.tv_sec = (time_t)(timeout_ns / 1000000000LL), .tv_nsec = (long)(timeout_ns % 1000000000LL)};
    int r;
    Py_BEGIN_ALLOW_THREADS
    r = ppoll(&p, 1, &ts, NULL);
    Py_END_ALLOW_THREADS
    if (r < 0 && errno == EINTR) return 0;  /* (a signal: its handler runs when we return) */
    if (r < 0) { PyErr_SetFromErrno(PyExc_OSError); return -1; }
    return r > 0;
}

/* pump: (frames taken) */
static long pump_core(UdpPort *self, PyObject *stamp, long long timeout_ns) {
    if (!self->table) { PyErr_SetString(PyExc_RuntimeError, "UdpPort: not initialised or cleared"); return -1; }
    self->pumped_at = PyFloat_AS_DOUBLE(stamp);
    if (outbox_flush(&self->outbox, self->fd) < 0) return -1;  /* what this process sent leaves before it waits */
    struct mmsghdr msgs[UDP_SLOTS];
    struct iovec iov[UDP_SLOTS];
    struct sockaddr_in from[UDP_SLOTS];
    long taken = 0;
    int waited = 0;
    for (;;) {
        memset(msgs, 0, sizeof msgs);
        for (int i = 0; i < UDP_SLOTS; i++) {
            iov[i].iov_base = self->in + (size_t)i * UDP_DATAGRAM;
            iov[i].iov_len = UDP_DATAGRAM;
            msgs[i].msg_hdr.msg_name = &from[i];
            msgs[i].msg_hdr.msg_namelen = sizeof from[i];
            msgs[i].msg_hdr.msg_iov = &iov[i];
            msgs[i].msg_hdr.msg_iovlen = 1;
        }
        int r = recvmmsg(self->fd, msgs, UDP_SLOTS, MSG_DONTWAIT, NULL);
        if (r < 0) {
            if (errno == EINTR || errno == ECONNREFUSED) continue;  /* (a refused send's ICMP is no frame) */
            if (errno != EAGAIN && errno != EWOULDBLOCK) { PyErr_SetFromErrno(PyExc_OSError); return -1; }
            if (taken || waited || timeout_ns <= 0) return taken;
            int w = wait_readable(self->fd, timeout_ns);
            if (w < 0) return -1;
            if (!w) return 0;
            waited = 1;  /* (readable now; a datagram dropped as foreign or malformed ends the wait) */
            continue;
        }
        for (int i = 0; i < r; i++) {
            self->datagrams_in += 1;
            if (msgs[i].msg_hdr.msg_namelen != sizeof(struct sockaddr_in) || from[i].sin_family != AF_INET ||
                !is_peer(self, &from[i])) {
                if (count_foreign(self, &from[i]) < 0) return -1;
                continue;
            }
            if (msgs[i].msg_hdr.msg_flags & MSG_TRUNC) { self->malformed += 1; continue; }
            long n = take_datagram(self, self->in + (size_t)i * UDP_DATAGRAM, msgs[i].msg_len, stamp);
            if (n < 0) return -1;
            taken += n;
        }
        /* fewer than a batch: the queue was empty a moment ago; asking again would cost a syscall
           to learn so (what arrives meanwhile is the next pump's) */
        if (r < UDP_SLOTS && (taken || waited || timeout_ns <= 0)) return taken;
    }
}

/* what a node's C receiver (RxNode, can.c) calls before it drains its queue: pump(t_ns * 1e-9) */
int udpport_pump(PyObject *port, long long t_ns) {
    double at = (double)t_ns * 1e-9;  /* (the stamp SharedBus.pump gives: now_ns * 1e-9) */
    if (at == ((UdpPort *)port)->pumped_at) return 0; /* pumped this step already: what came then is queued */
    PyObject *stamp = PyFloat_FromDouble(at);
    if (!stamp) return -1;
    long n = pump_core((UdpPort *)port, stamp, 0);
    Py_DECREF(stamp);
    return n < 0 ? -1 : 0;
}

/* pump(stamp, timeout) for C callers (sync.c's SyncWait): the frames taken, -1 with an exception set */
long udpport_pump_wait(PyObject *port, double stamp, long long timeout_ns) {
    PyObject *f = PyFloat_FromDouble(stamp);
    if (!f) return -1;
    long n = pump_core((UdpPort *)port, f, timeout_ns);
    Py_DECREF(f);
    return n;
}

static PyObject *UdpPort_pump(UdpPort *self, PyObject *args) {
    PyObject *stamp;
    double timeout = 0.0;
    if (!PyArg_ParseTuple(args, "O!|d", &PyFloat_Type, &stamp, &timeout)) return NULL;
    if (!(timeout >= 0.0) || timeout > 3600.0) { PyErr_SetString(PyExc_ValueError, "UdpPort.pump: timeout 0 to 3600 s"); return NULL; }
    long n = pump_core(self, stamp, (long long)(timeout * 1e9));
    if (n < 0) return NULL;
    return PyLong_FromLong(n);
}

static PyObject *UdpPort_pump_once(UdpPort *self, PyObject *stamp) {
    double at = PyFloat_AsDouble(stamp);
    if (at == -1.0 && PyErr_Occurred()) return NULL;
    if (!self->table) { PyErr_SetString(PyExc_RuntimeError, "UdpPort: not initialised or cleared"); return NULL; }
    if (at != self->pumped_at) {
        PyObject *f = PyFloat_FromDouble(at);
        if (!f) return NULL;
        long n = pump_core(self, f, 0);
        Py_DECREF(f);
        if (n < 0) return NULL;
    }
    Py_RETURN_NONE;
}

/* (sync.c: the plant side's SYNC, unaccounted, and the step's flush) */
int udpport_send(PyObject *port, PyObject *msg, int account) {
    if (!Py_IS_TYPE(port, &UdpPortType) || !((UdpPort *)port)->table) {
        PyErr_SetString(PyExc_TypeError, "an initialised UdpPort");
        return -1;
    }
    return port_send((UdpPort *)port, msg, Py_None, account);
}

int udpport_flush(PyObject *port, long long step) {
    UdpPort *self = (UdpPort *)port;
    self->outbox.step = step < 0 ? -1 : step;
    return outbox_flush(&self->outbox, self->fd);
}

static PyObject *UdpPort_send(UdpPort *self, PyObject *args) {
    PyObject *msg, *own = Py_None;
    int account = 1;
    if (!PyArg_ParseTuple(args, "O|Op", &msg, &own, &account)) return NULL;
    if (!self->table) { PyErr_SetString(PyExc_RuntimeError, "UdpPort: not initialised or cleared"); return NULL; }
    if (port_send(self, msg, own, account) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *UdpPort_flush(UdpPort *self, PyObject *args) {
    long long step = -1;
    if (!PyArg_ParseTuple(args, "|L", &step)) return NULL;
    self->outbox.step = step < 0 ? -1 : step;
    if (outbox_flush(&self->outbox, self->fd) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *UdpPort_schedule(UdpPort *self, PyObject *everies) {
    PyObject *seq = PySequence_Fast(everies, "UdpPort.schedule: a sequence of steps, one a peer");
    if (!seq) return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n != self->outbox.npeers) {
        Py_DECREF(seq);
        return PyErr_Format(PyExc_ValueError, "UdpPort.schedule: %zd steps for %d peers", n, self->outbox.npeers);
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        long every = PyLong_AsLong(PySequence_Fast_GET_ITEM(seq, i));
        if ((every == -1 && PyErr_Occurred()) || outbox_schedule(&self->outbox, (int)i, every) < 0) { Py_DECREF(seq); return NULL; }
    }
    Py_DECREF(seq);
    Py_RETURN_NONE;
}

static PyObject *UdpPort_sender(UdpPort *self, PyObject *own) {
    PortSender *s = PyObject_GC_New(PortSender, &PortSenderType);
    if (!s) return NULL;
    s->port = (UdpPort *)Py_NewRef(self);
    s->own = Py_NewRef(own);
    PyObject_GC_Track(s);
    return (PyObject *)s;
}

static PyObject *UdpPort_accept_only(UdpPort *self, PyObject *ids) {
    /* accept_only(ids | None): only the frames of these IDs are taken (a frozenset), or every one */
    if (ids != Py_None && !PyFrozenSet_Check(ids)) { PyErr_SetString(PyExc_TypeError, "accept_only: a frozenset or None"); return NULL; }
    Py_XSETREF(self->accept, ids == Py_None ? NULL : Py_NewRef(ids));
    Py_RETURN_NONE;
}

static PyMethodDef UdpPort_methods[] = {
    {"accept_only", (PyCFunction)UdpPort_accept_only, METH_O, "accept_only(ids | None): the IDs taken (None: all)"},
    {"pump", (PyCFunction)UdpPort_pump, METH_VARARGS,
     "pump(stamp, timeout=0.0) -> frames taken: every datagram waiting (up to timeout s for the first)"},
    {"pump_once", (PyCFunction)UdpPort_pump_once, METH_O, "pump_once(stamp): pump, unless this stamp's step was pumped"},
    {"send", (PyCFunction)UdpPort_send, METH_VARARGS, "send(msg, own=None, account=True): queue a frame for the peers; accounted: counted, its bits, looped back but to own"},
    {"flush", (PyCFunction)UdpPort_flush, METH_VARARGS,
     "flush(step=-1): the queued frames, one datagram to each peer due at step (-1: every one), held for the others"},
    {"schedule", (PyCFunction)UdpPort_schedule, METH_O, "schedule(everies): peer i reads at the steps k % everies[i] == 0 only"},
    {"sender", (PyCFunction)UdpPort_sender, METH_O, "sender(own) -> PortSender: send(msg) from the node of queue own"},
    {NULL}};

static PyMemberDef UdpPort_members[] = {
    {"received", T_LONGLONG, offsetof(UdpPort, received), READONLY, "frames received from the peers"},
    {"sent", T_LONGLONG, offsetof(UdpPort, sent), READONLY, "frames sent"},
    {"malformed", T_LONGLONG, offsetof(UdpPort, malformed), READONLY, "datagrams dropped as malformed"},
    {"foreign_total", T_LONGLONG, offsetof(UdpPort, foreign_total), READONLY, "datagrams dropped: of no peer"},
    {"datagrams_in", T_LONGLONG, offsetof(UdpPort, datagrams_in), READONLY, "datagrams received"},
    {"datagrams_out", T_LONGLONG, offsetof(UdpPort, outbox.datagrams_out), READONLY, "datagrams sent"},
    {NULL}};

PyTypeObject UdpPortType = {
    TB_GC_TYPE(UdpPort, "UdpPort(fd, peers, channel, table, every, frames, bits, heard, foreign, accept, on_unknown) (see the source)."),
    .tp_methods = UdpPort_methods,
    .tp_members = UdpPort_members,
};

/* (cleared: no port, a send raises) */
TB_GC_HOLDS(PortSender, port, own)
TB_GC_DEALLOC(PortSender)

int portsender_send(PyObject *sender, PyObject *msg) {
    PortSender *s = (PortSender *)sender;
    if (!s->port || !s->port->table) { PyErr_SetString(PyExc_RuntimeError, "PortSender: its port is gone"); return -1; }
    return port_send(s->port, msg, s->own, 1);
}

static PyObject *PortSender_call(PortSender *self, PyObject *args, PyObject *kw) {
    (void)kw;  /* (the C-API signature's) */
    PyObject *msg;
    if (!PyArg_ParseTuple(args, "O", &msg)) return NULL;
    if (portsender_send((PyObject *)self, msg) < 0) return NULL;
    Py_RETURN_NONE;
}

PyTypeObject PortSenderType = {
    TB_GC_TYPE_NO_NEW(PortSender, "A node's send(msg) onto its UdpPort (UdpPort.sender(own))."),
    .tp_call = (ternaryfunc)PortSender_call,
};
