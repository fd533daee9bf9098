/* outbox.c: a udp port's outgoing side (UdpPort, udp.c): the frames a step queued, one datagram
   to each peer, every peer in one sendmmsg.  A peer that reads the bus at every n-th step only
   (its node's components step every n master steps: a 1 kHz controller on a 2 kHz system) gets
   them at its steps: the datagrams of the steps between are held and go with the next one, in
   the same datagram where they fit, since a datagram to a process that will not read it is a
   wake-up for nothing (its queue would take the frames all the same, before it reads them).
   Python twin: testbench/can/port.py (PyUdpPort's flush). */
#include "speedups.h"
#include <errno.h>
#include <sys/socket.h>

int outbox_init(Outbox *o) {
    if (!o->out && !(o->out = PyMem_Malloc(UDP_DATAGRAM))) { PyErr_NoMemory(); return -1; }
    o->out_len = 0;
    o->step = -1;
    o->held_peers = 0;
    for (int i = 0; i < UDP_MAX_PEERS; i++) {
        o->every[i] = 1;
        o->held_len[i] = 0;
    }
    return 0;
}

void outbox_free(Outbox *o) {
    PyMem_Free(o->out);
    o->out = NULL;
    for (int i = 0; i < UDP_MAX_PEERS; i++) {
        PyMem_Free(o->held[i]);
        o->held[i] = NULL;
    }
}

/* peer i reads at the steps k with k % every == 0 only (every 1: each step) */
int outbox_schedule(Outbox *o, int i, long every) {
    if (i < 0 || i >= o->npeers || every < 1 || every > 1000000) {
        PyErr_Format(PyExc_ValueError, "UdpPort.schedule: peer %d of %d, every %ld steps: expected 1 to 1000000", i, o->npeers, every);
        return -1;
    }
    if (every > 1 && !o->held[i] && !(o->held[i] = PyMem_Malloc(UDP_DATAGRAM))) { PyErr_NoMemory(); return -1; }
    o->every[i] = (int)every;
    return 0;
}

static void add(struct mmsghdr *m, struct iovec *v, struct sockaddr_in *to, uint8_t *data, size_t len) {
    v->iov_base = data;
    v->iov_len = len;
    m->msg_hdr.msg_name = to;
    m->msg_hdr.msg_namelen = sizeof *to;
    m->msg_hdr.msg_iov = v;
    m->msg_hdr.msg_iovlen = 1;
}

/* the queue to each peer due at o->step (-1: every peer), held for the others */
int outbox_flush(Outbox *o, int fd) {
    if (o->out_len == 0 && o->held_peers == 0) return 0;
    struct mmsghdr msgs[2 * UDP_MAX_PEERS];
    struct iovec iov[2 * UDP_MAX_PEERS];
    int released[UDP_MAX_PEERS];
    int n = 0;
    memset(msgs, 0, sizeof msgs);
    for (int i = 0; i < o->npeers; i++) {
        size_t held = o->held_len[i];
        int due = o->step < 0 || o->every[i] <= 1 || o->step % o->every[i] == 0;
        int fits = held + o->out_len <= UDP_DATAGRAM;
        released[i] = 0;
        if (!due && (o->out_len == 0 || fits)) {
            if (o->out_len) {
                if (!held) o->held_peers += 1;
                memcpy(o->held[i] + held, o->out, o->out_len);
                o->held_len[i] = held + o->out_len;
            }
            continue;
        }
        /* due (or what is held has no room for more): the held frames go first */
        if (held && o->out_len && fits) {
            memcpy(o->held[i] + held, o->out, o->out_len);
            add(&msgs[n], &iov[n], &o->peers[i], o->held[i], held + o->out_len), n++;
        } else {
            if (held) add(&msgs[n], &iov[n], &o->peers[i], o->held[i], held), n++;
            if (o->out_len) add(&msgs[n], &iov[n], &o->peers[i], o->out, o->out_len), n++;
        }
        released[i] = held > 0;
    }
    int done = 0;
    while (done < n) {
        int r = sendmmsg(fd, msgs + done, (unsigned)(n - done), MSG_DONTWAIT);
        if (r < 0) {
            if (errno == EINTR) continue;
            /* a peer not (yet) listening (its ICMP refusal), or a full send buffer: that datagram
               is lost, as a frame no node acknowledges; the receivers' counters show the gap */
            if (errno == ECONNREFUSED || errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS) { done++; continue; }
            PyErr_SetFromErrno(PyExc_OSError);
            n = done;  /* (what was not sent is dropped with the queue) */
            break;
        }
        done += r;
    }
    o->datagrams_out += done;
    for (int i = 0; i < o->npeers; i++)
        if (released[i]) {
            o->held_len[i] = 0;
            o->held_peers -= 1;
        }
    o->out_len = 0;
    return PyErr_Occurred() ? -1 : 0;
}
