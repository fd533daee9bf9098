/* ls_bus_node: an FMI-LS-BUS CAN node (see model.toml).  Bus operations are 8-byte headers (OP
 * code, total length: uint32, little endian) and their arguments (FMI-LS-BUS 1.0, CAN). */
#define _POSIX_C_SOURCE 200112L
#include <math.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include "model.h"

enum { OP_FORMAT_ERROR = 0x01, OP_CAN_TRANSMIT = 0x10, OP_CANFD_TRANSMIT = 0x11, OP_CONFIRM = 0x20,
       OP_ARBITRATION_LOST = 0x30, OP_BUS_ERROR = 0x31, OP_CONFIGURATION = 0x40 };
enum { PARAM_CAN_BAUDRATE = 1, PARAM_ARBITRATION_LOST_BEHAVIOR = 4 };
enum { BUFFER_AND_RETRANSMIT = 1, DISCARD_AND_NOTIFY = 2 };

static void put_u32(unsigned char *p, unsigned int v) {
    p[0] = (unsigned char)v; p[1] = (unsigned char)(v >> 8); p[2] = (unsigned char)(v >> 16); p[3] = (unsigned char)(v >> 24);
}
static unsigned int get_u32(const unsigned char *p) {
    return (unsigned int)p[0] | (unsigned int)p[1] << 8 | (unsigned int)p[2] << 16 | (unsigned int)p[3] << 24;
}
static void put_header(unsigned char *p, unsigned int code, unsigned int length) {
    put_u32(p, code);
    put_u32(p + 4, length);
}

void model_reset(ModelInstance *m) {
    memset(&m->state, 0, sizeof m->state);
}

ModelStatus model_initialize(ModelInstance *m) {
    if (!(m->r[VR_tx_period] >= 0.0) || m->r[VR_tx_length] > 64) {
        model_error(m, "tx_period must be >= 0 s and tx_length at most 64 bytes");
        return MODEL_ERROR;
    }
    m->state.next_tx = m->r[VR_tx_period] > 0.0 ? m->time + m->r[VR_tx_period] : INFINITY;
    m->state.announce = 1;
    return MODEL_OK;
}

ModelStatus model_calculate(ModelInstance *m) {
    (void)m;
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    (void)m; (void)t; (void)h;  /* nothing between events */
    return MODEL_OK;
}

double model_next_event(ModelInstance *m) { return m->state.next_tx; }

#define BURST_INTERVAL 0.25  /* s */

double model_countdown(ModelInstance *m, unsigned int vr) {
    if (vr != VR_burst || !m->state.announce) return -1.0;
    m->state.announce = 0;
    return BURST_INTERVAL;
}

/* One CAN (FD above 8 bytes) Transmit into out; its length. */
static size_t transmit(ModelInstance *m, unsigned char *out) {
    unsigned int n = (unsigned int)m->r[VR_tx_length], i, malformed = (unsigned int)m->r[VR_malformed];
    int fd = n > 8 && malformed != 3;
    size_t fixed = fd ? 17 : 16, length = fixed + n;
    unsigned char *p = out;
    put_header(p, malformed == 2 ? 0x0077u : fd ? OP_CANFD_TRANSMIT : OP_CAN_TRANSMIT,
               (unsigned int)(malformed == 1 ? length - 2 : length));
    put_u32(p + 8, (unsigned int)m->r[VR_tx_id]);
    p[12] = m->r[VR_tx_extended] != 0.0;  /* ide */
    p[13] = fd ? 1 : 0;                   /* rtr (CAN) or brs (CAN FD) */
    if (fd) p[14] = 0;                    /* esi */
    p[fixed - 2] = (unsigned char)n;
    p[fixed - 1] = (unsigned char)(n >> 8);
    for (i = 0; i < n; i++) p[fixed + i] = (unsigned char)(i + 1 + m->state.counter);
    return length;
}

ModelStatus model_enter_event(ModelInstance *m) {
    unsigned char out[2048];
    size_t n = 0;
    if (!m->state.configured) {  /* at the start: the Configuration it asks for */
        m->state.configured = 1;
        if (m->r[VR_baud_rate] > 0) {
            put_header(out, OP_CONFIGURATION, 13);
            out[8] = PARAM_CAN_BAUDRATE;
            put_u32(out + 9, (unsigned int)m->r[VR_baud_rate]);
            n += 13;
        }
        put_header(out + n, OP_CONFIGURATION, 10);
        out[n + 8] = PARAM_ARBITRATION_LOST_BEHAVIOR;
        out[n + 9] = m->r[VR_discard_on_loss] != 0.0 ? DISCARD_AND_NOTIFY : BUFFER_AND_RETRANSMIT;
        n += 10;
    }
    if (m->time >= m->state.next_tx - 1e-9) {
        n += transmit(m, out + n);
        m->r[VR_sent] += 1;
        m->state.counter++;
        m->state.next_tx += m->r[VR_tx_period];
    }
    if (n) {
        m->r[VR_CanChannel_Tx_Clock] = 1.0;
        return model_set_bytes(m, VR_CanChannel_Tx_Data, out, n);
    }
    return MODEL_OK;
}

/* Its hostile mode, from hostile_at on (0: none). */
static unsigned int hostile(const ModelInstance *m) {
    return m->time + 1e-12 >= m->r[VR_hostile_at] ? (unsigned int)m->r[VR_hostile] : 0u;
}

void model_hook_next_event(ModelInstance *m, int *defined, double *next) {
    unsigned int mode = hostile(m);
    if (mode < 3 || mode > 6) return;
    *defined = 1;
    *next = mode == 3 ? NAN : mode == 4 ? INFINITY : mode == 5 ? -1.0 : m->time;
}

void model_hook_binary(ModelInstance *m, unsigned int vr, const unsigned char **value, size_t *size) {
    unsigned int mode = hostile(m);
    if (vr != VR_CanChannel_Tx_Data || (mode != 7 && mode != 8)) return;
    if (mode == 7) *value = NULL;
    *size = mode == 7 ? 32 : 2049;  /* (the slot holds 2049 bytes: read, it would not overrun) */
}

void model_hook_step(ModelInstance *m, int *early, double *last_time) {
    if (hostile(m) != 9) return;
    *early = 1;
    *last_time = NAN;
}

/* Every SOCK_SEQPACKET socket of its process (an isolated FMU's line to the bench) gets what the
 * bench does not expect: a message of an unknown kind, or message parts without end. */
static void write_to_sockets(int flood) {
    static unsigned char part[32769] = {'+'};
    int fd, type, i;
    for (fd = 3; fd < 1024; fd++) {
        socklen_t len = sizeof type;
        if (getsockopt(fd, SOL_SOCKET, SO_TYPE, &type, &len) != 0 || type != SOCK_SEQPACKET) continue;
        if (!flood) send(fd, "Zjunk", 5, 0);
        for (i = 0; flood && i < 2100; i++) send(fd, part, sizeof part, 0);  /* 69 MB */
    }
}

ModelStatus model_update_discrete(ModelInstance *m) {
    switch (hostile(m)) {
    case 1: { volatile int *p = NULL; *p = 1; break; }
    case 2: for (;;) { struct timespec ts = {1, 0}; nanosleep(&ts, NULL); }
    case 10: write_to_sockets(0); break;
    case 11: write_to_sockets(1); break;
    default: break;
    }
    if (m->r[VR_burst] != 0.0) {
        m->r[VR_bursts] += 1;
        m->r[VR_last_burst_s] = m->time;
        m->state.announce = 1;
    }
    if (m->r[VR_sample] != 0.0) {
        m->r[VR_samples] += 1;
        m->r[VR_last_sample_s] = m->time;
    }
    if (m->r[VR_CanChannel_Rx_Clock] != 0.0) {
        size_t len, at = 0;
        const unsigned char *b = model_bytes(m, VR_CanChannel_Rx_Data, &len);
        while (at + 8 <= len) {
            unsigned int code = get_u32(b + at), length = get_u32(b + at + 4);
            if (length < 8 || at + length > len) {
                model_error(m, "Rx_Data: an operation of %u bytes at byte %zu runs past the %zu given", length, at, len);
                return MODEL_ERROR;
            }
            if ((code == OP_CAN_TRANSMIT && length >= 16) || (code == OP_CANFD_TRANSMIT && length >= 17)) {
                size_t fixed = code == OP_CAN_TRANSMIT ? 16 : 17, i, n = (size_t)b[at + fixed - 2] | (size_t)b[at + fixed - 1] << 8;
                m->r[VR_rx_frames] += 1;
                m->r[VR_rx_last_id] = get_u32(b + at + 8);
                for (i = 0; i < n && fixed + i < length; i++) m->r[VR_rx_bytes] += b[at + fixed + i];
            } else if (code == OP_CONFIRM) {
                m->r[VR_confirms] += 1;
            } else if (code == OP_ARBITRATION_LOST) {
                m->r[VR_arbitration_lost] += 1;
            } else if (code == OP_BUS_ERROR) {
                m->r[VR_bus_errors] += 1;
            }
            at += length;
        }
    }
    return MODEL_OK;
}
