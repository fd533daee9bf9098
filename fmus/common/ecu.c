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

#if ECU_SECOC
/* SecOC, as testbench/can/secoc.py (the twin) and testbench/_speedups/can.c lay it out: after the
 * payload ECU_SECOC_FRESHNESS_BITS of truncated freshness value (the trip counter's low
 * ECU_SECOC_TRIP_BITS, the message counter's low rest), the MAC's ECU_SECOC_MAC_BITS most
 * significant bits, most significant first, then zeros; MAC = HMAC-SHA256 over the data ID (4
 * bytes big-endian, bit 31 for a 29-bit ID), the payload and trip << 32 | counter (8 bytes). */
#define ECU_SECOC_COUNTER_BITS (ECU_SECOC_FRESHNESS_BITS - ECU_SECOC_TRIP_BITS)
#define ECU_SECOC_TRAILER ((ECU_SECOC_FRESHNESS_BITS + ECU_SECOC_MAC_BITS + 7) / 8)

static void ecu_put_bits(unsigned char *d, int *pos, unsigned long long v, int n) {
    int i;
    for (i = n - 1; i >= 0; i--, (*pos)++)
        if ((v >> i) & 1) d[*pos / 8] |= (unsigned char)(0x80 >> (*pos % 8));
}

static unsigned long long ecu_get_bits(const unsigned char *d, int *pos, int n) {
    unsigned long long v = 0;
    int i;
    for (i = 0; i < n; i++, (*pos)++) v = (v << 1) | ((d[*pos / 8] >> (7 - *pos % 8)) & 1);
    return v;
}

static unsigned long long ecu_fv_tag(const ModelInstance *m) {
    return ECU_SECOC_TRIP_BITS ? m->ecu.trip & ((1ull << ECU_SECOC_TRIP_BITS) - 1) : 0;
}

static void ecu_mac(const ModelInstance *m, const EcuFrame *f, const unsigned char *d, unsigned long long counter,
                    unsigned char mac[32]) {
    unsigned char id[4], fv[8];
    unsigned int data_id = f->id | (f->extended ? 0x80000000u : 0u);
    unsigned long long full = ((unsigned long long)m->ecu.trip << 32) | (counter & 0xFFFFFFFFull);
    int i;
    for (i = 0; i < 4; i++) id[i] = (unsigned char)(data_id >> (24 - 8 * i));
    for (i = 0; i < 8; i++) fv[i] = (unsigned char)(full >> (56 - 8 * i));
    tb_hmac3(&m->ecu.key, id, 4, d, (size_t)f->dlc, fv, 8, mac);
}

/* the trailer and padding after the payload d[0..dlc) */
static void ecu_protect(const ModelInstance *m, const EcuFrame *f, unsigned char *d, unsigned long long counter) {
    unsigned char mac[32], *t = d + f->dlc;
    int pos = 0, left, i;
    ecu_mac(m, f, d, counter, mac);
    memset(t, 0, (size_t)(f->wire - f->dlc));
    ecu_put_bits(t, &pos, (ecu_fv_tag(m) << ECU_SECOC_COUNTER_BITS) | (counter & ((1ull << ECU_SECOC_COUNTER_BITS) - 1)),
                 ECU_SECOC_FRESHNESS_BITS);
    for (left = ECU_SECOC_MAC_BITS, i = 0; left > 0; left -= 8, i++)
        ecu_put_bits(t, &pos, (unsigned long long)(mac[i] >> (left < 8 ? 8 - left : 0)), left < 8 ? left : 8);
}

/* 0 fresh and authentic, 4 the MAC fails (or the padding is not zero), 5 not fresh */
static int ecu_verify(ModelInstance *m, int k, const unsigned char *d) {
    const EcuFrame *f = &ECU_RX[k];
    const unsigned char *t = d + f->dlc;
    const unsigned long long mask = (1ull << ECU_SECOC_COUNTER_BITS) - 1;
    unsigned char mac[32];
    int pos = 0, left, i;
    unsigned long long fv = ecu_get_bits(t, &pos, ECU_SECOC_FRESHNESS_BITS), delta;
    long long last = m->ecu.fv_last[k], n;
    if ((fv >> ECU_SECOC_COUNTER_BITS) != ecu_fv_tag(m)) return 5;  /* another run's trip */
    delta = ((fv & mask) - (unsigned long long)last) & mask;
    if (delta == 0 || delta > (mask >> 1) + 1) return 5;  /* not ahead of the last accepted */
    n = last + (long long)delta;
    if (n >> 32) return 5;
    ecu_mac(m, f, d, (unsigned long long)n, mac);
    for (left = ECU_SECOC_MAC_BITS, i = 0; left > 0; left -= 8, i++) {
        int b = left < 8 ? left : 8;
        if (ecu_get_bits(t, &pos, b) != (unsigned long long)(mac[i] >> (8 - b))) return 4;
    }
    for (i = f->dlc + ECU_SECOC_TRAILER; i < f->wire; i++)
        if (d[i]) return 4;
    m->ecu.fv_last[k] = n;
    return 0;
}
#endif

/* A received frame: checked (SecOC's freshness and MAC first, then checksum, repeated counter,
 * range) and decoded into r[]; 0 if taken, 4 its MAC failed, 5 it was not fresh, else 1. */
static int ecu_receive(ModelInstance *m, int k, const unsigned char *d, int n) {
    const EcuFrame *f = &ECU_RX[k];
    unsigned long long w, wbe;
    double values[64];
    int i;
    if (n != f->wire) return 1;
#if ECU_SECOC
    if (f->secured) {
        int c = ecu_verify(m, k, d);
        if (c) return c;
    }
#endif
    n = f->dlc;  /* the payload (a secured frame's trailer after it) */
    w = ecu_word(d, n, 0);
    wbe = ecu_word(d, n, 1);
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
#if ECU_SECOC
    if (f->secured) ecu_protect(m, f, d, m->ecu.fv[k]++);
#endif
}

void model_reset(ModelInstance *m) {
    int k;
    memset(&m->ecu, 0, sizeof m->ecu);
    for (k = 0; k <= ECU_N_RX; k++) m->ecu.last_counter[k] = -1;
#if ECU_SECOC
    for (k = 0; k <= ECU_N_RX; k++) m->ecu.fv_last[k] = -1;
#endif
    controller_reset(m);
}

ModelStatus model_initialize(ModelInstance *m) {
#if ECU_SECOC
    size_t nkey;
    const unsigned char *key = model_bytes(m, VR_secoc_key, &nkey);
    if (nkey < 16) {
        model_error(m, "secoc_key: %zu bytes; its secured frames need the scenario's key (16 to 64 bytes)", nkey);
        return MODEL_ERROR;
    }
    if (!(m->r[VR_secoc_trip] >= 1.0 && m->r[VR_secoc_trip] < 4294967296.0)) {
        model_error(m, "secoc_trip: %g; expected the run's trip counter, 1 to 2**32 - 1", m->r[VR_secoc_trip]);
        return MODEL_ERROR;
    }
    tb_hmac_init(&m->ecu.key, key, nkey);
    m->ecu.trip = (unsigned int)m->r[VR_secoc_trip];
#endif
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
            memset(out + n, 0, fixed + (size_t)f->wire);
            put_u32(out + n, f->fd ? ECU_OP_CANFD_TRANSMIT : ECU_OP_CAN_TRANSMIT);
            put_u32(out + n + 4, (unsigned int)(fixed + (size_t)f->wire));
            put_u32(out + n + 8, f->id);
            out[n + 12] = (unsigned char)(f->extended != 0);
            out[n + 13] = (unsigned char)(f->fd != 0);  /* rtr 0 (CAN) or brs (CAN FD) */
            out[n + fixed - 2] = (unsigned char)f->wire;
            ecu_encode(m, k, out + n + fixed);
            n += fixed + (size_t)f->wire;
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
                    int verdict = fixed + (size_t)n <= length ? ecu_receive(m, k, b + at + fixed, n) : 1;
                    if (verdict == 0) {
                        m->r[VR_ecu_rx_frames] += 1;
                        break;
                    }
                    m->r[VR_ecu_rx_rejected] += 1;
#if ECU_SECOC
                    if (verdict == 4) m->r[VR_ecu_rx_mac] += 1;
                    if (verdict == 5) m->r[VR_ecu_rx_freshness] += 1;
#endif
                    break;
                }
            }
            at += length;
        }
    }
    return MODEL_OK;
}
