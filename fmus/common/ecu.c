/* The ECU variant of a controller: the controller's model (model.c, included below with its
 * functions renamed) behind a CAN codec and an FMI-LS-BUS terminal.  Its bus-carried inputs are
 * locals written from the frames it receives in Rx_Data; its outputs go out as frames in Tx_Data
 * at each sent frame's cycle, with the DBC's end-to-end protection.  Python twin of the codec:
 * testbench/can/codec.py (FrameCodec) with testbench/can/e2e.py; of the terminal:
 * testbench/can/lsbus_node.py, the bench's side of the same operations. */
#include <math.h>
#include <string.h>
#include "model.h"

/* the controller's own functions, under the names they are renamed to (a model may call one
 * before it defines it, as model.h declared it) */
void controller_reset(ModelInstance *m);
ModelStatus controller_initialize(ModelInstance *m);
ModelStatus controller_calculate(ModelInstance *m);
ModelStatus controller_do_step(ModelInstance *m, double t, double h);

#define model_reset controller_reset
#define model_initialize controller_initialize
#define model_calculate controller_calculate
#define model_do_step controller_do_step
#include "model.c"
#undef model_reset
#undef model_initialize
#undef model_calculate
#undef model_do_step

enum { ECU_OP_CAN_TRANSMIT = 0x10, ECU_OP_CANFD_TRANSMIT = 0x11 };
#define ECU_TIE 1e-6  /* as codec.py's TIE: near a half raw step, the half step, rounded half to even */

static unsigned char ecu_crc8(unsigned char crc, const unsigned char *d, int n, int skip) {
    int i, b;
    for (i = 0; i < n; i++) {
        if (i == skip) continue;
        crc ^= d[i];
        for (b = 0; b < 8; b++) crc = (unsigned char)(crc & 0x80 ? (crc << 1) ^ 0x1D : crc << 1);
    }
    return (unsigned char)(crc ^ 0xFF);
}

static unsigned long long ecu_word(const unsigned char *d, int n, int big_endian) {
    unsigned long long w = 0;
    int i;
    for (i = 0; i < n && i < 8; i++) w |= (unsigned long long)d[big_endian ? n - 1 - i : i] << (8 * i);
    return w;
}

static void put_u32(unsigned char *p, unsigned int v) {
    p[0] = (unsigned char)v; p[1] = (unsigned char)(v >> 8); p[2] = (unsigned char)(v >> 16); p[3] = (unsigned char)(v >> 24);
}
static unsigned int get_u32(const unsigned char *p) {
    return (unsigned int)p[0] | (unsigned int)p[1] << 8 | (unsigned int)p[2] << 16 | (unsigned int)p[3] << 24;
}

/* A received frame: checked (checksum, repeated counter, range) and decoded into r[]; 0 if taken. */
static int ecu_receive(ModelInstance *m, int k, const unsigned char *d, int n) {
    const EcuFrame *f = &ECU_RX[k];
    unsigned long long w = ecu_word(d, n, 0), wbe = ecu_word(d, n, 1);
    double values[64];
    int i;
    if (n != f->dlc) return 1;
    if (f->counter_length) {
        int c = (int)(((f->counter_big_endian ? wbe : w) >> f->counter_shift) & ((1ull << f->counter_length) - 1));
        if (ecu_crc8(f->crc_seed, d, n, f->checksum_byte) != d[f->checksum_byte]) return 1;
        if (c == m->ecu.last_counter[k]) return 1;  /* a repeated frame: stale */
        m->ecu.last_counter[k] = c;
    }
    for (i = 0; i < f->n && i < 64; i++) {
        const EcuRxSignal *s = &f->rx[i];
        unsigned long long mask = s->length >= 64 ? ~0ull : (1ull << s->length) - 1;
        long long r = (long long)(((s->big_endian ? wbe : w) >> s->shift) & mask);
        double x;
        if (s->is_signed && s->length < 64 && (r & (1ll << (s->length - 1)))) r -= 1ll << s->length;
        x = s->mode == 0 ? (double)r : s->mode == 1 ? (double)r / s->divisor : (double)r * s->scale;
        x += s->offset;
        if (s->ranged && !(x >= s->minimum && x <= s->maximum)) return 1;
        values[i] = x;
    }
    for (i = 0; i < f->n && i < 64; i++) m->r[f->rx[i].slot] = values[i];
    return 0;
}

/* A sent frame's payload from r[] (NaN and infinities: raw 0, as nothing better can be sent). */
static void ecu_encode(ModelInstance *m, int k, unsigned char *d) {
    const EcuFrame *f = &ECU_TX[k];
    unsigned long long w = 0, wbe = 0;
    int i;
    for (i = 0; i < f->n; i++) {
        const EcuTxSignal *s = &f->tx[i];
        unsigned long long mask = s->length >= 64 ? ~0ull : (1ull << s->length) - 1;
        long long r = 0;
        if (s->slot >= 0 && isfinite(m->r[s->slot])) {
            double y = (m->r[s->slot] - s->offset) / s->scale, rr = nearbyint(y), dd = y - rr;
            if (dd >= 0.5 - ECU_TIE || dd <= ECU_TIE - 0.5) {  /* tie-safe: the half step, half to even */
                double lo = dd > 0 ? rr : rr - 1;
                rr = fmod(lo, 2.0) != 0.0 ? lo + 1 : lo;
            }
            if (rr < (double)s->raw_min) rr = (double)s->raw_min;
            if (rr > (double)s->raw_max) rr = (double)s->raw_max;
            r = (long long)rr;
        } else {
            r = s->raw_min > 0 ? s->raw_min : s->raw_max < 0 ? s->raw_max : 0;
        }
        if (s->big_endian) wbe |= ((unsigned long long)r & mask) << s->shift;
        else w |= ((unsigned long long)r & mask) << s->shift;
    }
    if (f->counter_length) {
        unsigned long long c = (unsigned long long)(m->ecu.counter[k] & ((1u << f->counter_length) - 1));
        if (f->counter_big_endian) wbe |= c << f->counter_shift;
        else w |= c << f->counter_shift;
        m->ecu.counter[k]++;
    }
    for (i = 0; i < f->dlc && i < 8; i++)
        d[i] = (unsigned char)((w >> (8 * i)) | (wbe >> (8 * (f->dlc - 1 - i))));
    if (f->counter_length) d[f->checksum_byte] = ecu_crc8(f->crc_seed, d, f->dlc, f->checksum_byte);
}

void model_reset(ModelInstance *m) {
    int k;
    memset(&m->ecu, 0, sizeof m->ecu);
    for (k = 0; k <= ECU_N_RX; k++) m->ecu.last_counter[k] = -1;
    controller_reset(m);
}

ModelStatus model_initialize(ModelInstance *m) {
    m->ecu.next_tx = m->time;  /* the first frames right after initialization, as the bench's nodes send theirs */
    return controller_initialize(m);
}

ModelStatus model_calculate(ModelInstance *m) { return controller_calculate(m); }
ModelStatus model_do_step(ModelInstance *m, double t, double h) { return controller_do_step(m, t, h); }

double model_next_event(ModelInstance *m) { return ECU_N_TX ? m->ecu.next_tx : INFINITY; }

double model_countdown(ModelInstance *m, unsigned int vr) {
    (void)m; (void)vr;
    return -1.0;
}

/* At a send time: every sent frame due, as CAN (FD) Transmit operations in its terminal's Tx_Data. */
ModelStatus model_enter_event(ModelInstance *m) {
    unsigned char out[ECU_N_TX * 17 + 64 * ECU_N_TX + 8];
    int k, t;
    ModelStatus s;
    if (!ECU_N_TX || m->time < m->ecu.next_tx - 1e-9) return MODEL_OK;
    s = controller_calculate(m);
    if (s > MODEL_WARNING) return s;
    for (t = 0; t < ECU_N_TERMINALS; t++) {
        size_t n = 0;
        for (k = 0; k < ECU_N_TX; k++) {
            const EcuFrame *f = &ECU_TX[k];
            size_t fixed = f->fd ? 17 : 16;
            if (f->terminal != t) continue;
            memset(out + n, 0, fixed + (size_t)f->dlc);
            put_u32(out + n, f->fd ? ECU_OP_CANFD_TRANSMIT : ECU_OP_CAN_TRANSMIT);
            put_u32(out + n + 4, (unsigned int)(fixed + (size_t)f->dlc));
            put_u32(out + n + 8, f->id);
            out[n + 12] = (unsigned char)(f->extended != 0);
            out[n + 13] = (unsigned char)(f->fd != 0);  /* rtr 0 (CAN) or brs (CAN FD) */
            out[n + fixed - 2] = (unsigned char)f->dlc;
            ecu_encode(m, k, out + n + fixed);
            n += fixed + (size_t)f->dlc;
            m->r[VR_ecu_tx_frames] += 1;
        }
        if (!n) continue;
        m->r[ECU_TERMINALS[t].tx_clock] = 1.0;
        s = model_set_bytes(m, (unsigned int)ECU_TERMINALS[t].tx_data, out, n);
        if (s > MODEL_WARNING) return s;
    }
    m->ecu.next_tx += ECU_TX[0].cycle_s;
    return MODEL_OK;
}

/* The operations in each ticked terminal's Rx_Data: the frames it reads decoded, the rest (its
 * own frames' Confirms, other frames, bus errors) passed over. */
ModelStatus model_update_discrete(ModelInstance *m) {
    int t;
    for (t = 0; t < ECU_N_TERMINALS; t++) {
        size_t len, at = 0;
        const unsigned char *b;
        if (m->r[ECU_TERMINALS[t].rx_clock] == 0.0) continue;
        b = model_bytes(m, (unsigned int)ECU_TERMINALS[t].rx_data, &len);
        while (at + 8 <= len) {
            unsigned int code = get_u32(b + at), length = get_u32(b + at + 4);
            if (length < 8 || at + length > len) {
                model_error(m, "Rx_Data: an operation of %u bytes at byte %zu runs past the %zu given", length, at, len);
                return MODEL_ERROR;
            }
            if ((code == ECU_OP_CAN_TRANSMIT && length >= 16) || (code == ECU_OP_CANFD_TRANSMIT && length >= 17)) {
                size_t fixed = code == ECU_OP_CAN_TRANSMIT ? 16 : 17;
                unsigned int id = get_u32(b + at + 8);
                int n = (int)((size_t)b[at + fixed - 2] | (size_t)b[at + fixed - 1] << 8), k;
                for (k = 0; k < ECU_N_RX; k++) {
                    const EcuFrame *f = &ECU_RX[k];
                    if (f->terminal != t || f->id != id || f->extended != (b[at + 12] != 0)) continue;
                    if (fixed + (size_t)n <= length && ecu_receive(m, k, b + at + fixed, n) == 0) m->r[VR_ecu_rx_frames] += 1;
                    else m->r[VR_ecu_rx_rejected] += 1;
                    break;
                }
            }
            at += length;
        }
    }
    return MODEL_OK;
}
