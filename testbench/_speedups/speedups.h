/* speedups.h: what the accelerator's files share (one extension module, testbench._speedups).

The structures two files use (a CAN node's TxNode and RxNode, which the step plan calls
directly; the FmiStepper the step plan steps; the RxFrame whose decoder the log rows use), the
type objects the module registers, and the functions one file calls in another.  Everything
else stays static in its file.  The layout of can.Message's slots (M_*, SLOT) is read once by
configure() (can.c).
*/
#ifndef TESTBENCH_SPEEDUPS_H
#define TESTBENCH_SPEEDUPS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include "pytype.h"  /* (the types' traverse, clear, dealloc and fixed fields) */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>
#include <signal.h>
#include <unistd.h>
#include <netinet/in.h>
#include "../../fmus/common/hmac_sha256.h"  /* (shared with the ECU variant's C: one SHA-256) */

#define UDP_MAX_PEERS 16
#define UDP_DATAGRAM 4096  /* what one datagram carries at most (about 50 CAN FD frames) */

/* a udp port's outgoing side (outbox.c): the frames queued since the last flush, the peers, and
   per peer the steps it reads at (every) and the datagrams held for it until then */
typedef struct {
    struct sockaddr_in peers[UDP_MAX_PEERS];
    int npeers;
    uint8_t *out;  /* the frames' records queued since the last flush */
    size_t out_len;
    long long step;  /* the step flushes are for (-1: every peer is due) */
    int every[UDP_MAX_PEERS];
    uint8_t *held[UDP_MAX_PEERS];  /* UDP_DATAGRAM bytes each, for a peer with every > 1 */
    size_t held_len[UDP_MAX_PEERS];
    int held_peers;  /* how many peers have held_len > 0 */
    long long datagrams_out;
} Outbox;

enum { M_TIMESTAMP, M_ID, M_EXT, M_REMOTE, M_ERROR, M_CHANNEL, M_DLC, M_DATA, M_FD, M_RX, M_BRS, M_ESI, M_N };

#define SLOT(obj, k) (*(PyObject **)((char *)(obj) + slot_offset[k]))

typedef struct {
    int byte, width, shift;  /* the window: bytes [byte, byte + width); the bits at shift in its word */
    int big_endian;
} Place;

typedef struct {
    int src;  /* TxFrame: index into the output buffer, -1: a constant; RxFrame: index into inputs */
    int shift, length, big_endian, is_signed;
    Place at;
    uint64_t mask;
    double scale, offset;
    long long raw_min, raw_max;  /* TxFrame */
    uint64_t const_bits;         /* TxFrame constant, already shifted within its window */
    int mode;                    /* RxFrame: 0 raw, 1 raw / divisor, 2 raw * scale */
    double divisor;
    int has_range;
    double minimum, maximum;
} Signal;

/* A secured frame's SecOC layout (testbench/can/secoc.py, the twin): the trailer after the
   authentic payload, the run's trip counter and the keyed HMAC states. */
typedef struct {
    int on;
    int wire;                    /* bytes on the wire: payload, trailer, padding */
    int fbits, tbits, cbits, mbits, trailer, pad_shift;
    uint32_t trip, trip_tag, data_id;
    uint64_t cmask;              /* the message counter's bits in the truncated freshness value */
    TbHmacKey key;
} Secoc;

typedef struct {
    int dlc;  /* the (authentic) payload the signals are laid out in */
    Secoc sec;
    int has_counter, counter_shift, counter_be;
    Place counter_at;
    uint64_t counter_mask;
    int protected_, checksum_byte;
    int crc_seed;
} Layout;

/* ---- shared by can.c, tx.c and rx.c: the layouts' windows, the E2E CRC, the bit budget -------- */
#define MAX_DLC 64
extern uint8_t crc_table[256];
extern int configured;

typedef struct {
    PyObject_HEAD
    double bits_per_step, bits_left, bits_total, bits_max;
    long long steps, frames;
} BusBudget;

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

static inline int wire_of(const Layout *L) { return L->sec.on ? L->sec.wire : L->dlc; }

static inline uint8_t crc_of(const Layout *L, const uint8_t *d) {
    uint8_t c = (uint8_t)L->crc_seed;
    for (int i = 0; i < L->dlc; i++)
        if (i != L->checksum_byte) c = crc_table[c ^ d[i]];
    return c ^ 0xFF;
}

/* A frame fits this step's bits, or is longer than a step and the bus is idle at the step's
   start (nothing carried in, nothing sent yet): it then goes on into the next steps, as a real bus
   sends it.  (budget.py's budget_fits is its twin.) */
static inline int budget_fits(const BusBudget *bus, double bits) {
    return bus->bits_left >= bits || (bits > bus->bits_per_step && bus->bits_left >= bus->bits_per_step);
}

int place(Place *p, int dlc, int shift, int length, int big_endian);
int parse_layout(Layout *L, int dlc, PyObject *counter, int checksum_byte, int crc_seed);
int parse_secoc(Layout *L, PyObject *sec);
void secoc_protect(const Layout *L, uint8_t *d, uint64_t counter);
int secoc_verify(const Layout *L, const uint8_t *d, long long last, long long *counter);
int parse_signals(PyObject *signals, Signal **out, int *n, int rx, int dlc);

typedef struct {
    PyObject_HEAD
    Layout L;
    int nsig;
    Signal *sig;
    int nsrc;
    int *src;        /* the distinct source indices, for on-change */
    double *last;    /* their values when last sent */
    int have_last;
    long long counter;
    long long fv;    /* SecOC: the message counter the next frame's freshness value carries */
    long long period;
    int on_change;
    double bits;         /* on the wire, the data phase's at its bit rate (fractional for CAN FD) */
    int extended, fd;    /* fd: a CAN FD frame, sent with the data phase's bit rate */
    PyObject *frame_id;  /* int */
    PyObject *dlc_obj;   /* int */
    PyObject *bus;       /* the network's _Bus: bits_left, frames */
    PyObject *bus_name;  /* str: Message.channel and the frames entry */
    PyObject *routes;    /* lockstep: the sending handle's {id: (queue, ...)} cache, or NULL */
    PyObject *handle;    /* lockstep: the sending handle (its _route fills the cache) */
    PyObject *send;      /* other interfaces: the handle's send */
    Py_buffer values;    /* the component's output buffer */
    int have_values;
} TxFrame;

typedef struct {
    PyObject_HEAD
    PyObject *frames, *sent, *sender, *on_anomaly;
    long long t0, h, every, phase;
    int silenced;
} TxNode;

static inline long long floor_div(long long a, long long b) {
    long long q = a / b;
    return (a % b != 0 && (a < 0) != (b < 0)) ? q - 1 : q;
}

typedef struct {
    PyObject_HEAD
    Layout L;
    int nsig;
    Signal *sig;
    long long last_counter, lost, last_valid, received;
    long long fv_last;  /* SecOC: the last accepted message counter (-1: none yet) */
    Py_buffer inputs;
    int have_inputs;
} RxFrame;

typedef struct {
    PyObject_HEAD
    PyObject *sources, *rx, *on_anomaly, *on_watchdog;
    long long t0, h, deadline;
    int watchdog, tripped;
} RxNode;

typedef struct {
    int type;
    void *fn;
    const unsigned int *vr;
    size_t nvr, n;
    void *values;
    Py_ssize_t start;
    double *last;
    int have_last;
    double lo, hi_excl;  /* an integer type's range: lo <= r < hi_excl (both exact in a double) */
} Typed;

typedef struct {
    PyObject_HEAD
    int version;
    void *set, *step, *get, *instance;
    Typed *tin, *tout;
    int ntin, ntout;
    const unsigned int *in_vr, *out_vr;
    size_t n_in_vr, n_out_vr, n_in, n_out;
    double *in, *out;
    bool event, terminate, early;
    double last_time;
    PyObject *keep; /* whatever owns the memory the pointers point into */
} FmiStepper;

extern PyTypeObject *message_type;
extern PyObject *str_bits_left;
extern PyObject *str_frames;
extern PyObject *str_route;
extern PyTypeObject BusBudgetType;
extern PyTypeObject TxFrameType;
extern PyTypeObject TxNodeType;
extern PyTypeObject RxFrameType;
extern PyTypeObject RxNodeType;
extern PyTypeObject RowTemplateType;
extern PyTypeObject RowCellsType;
extern PyTypeObject RowBatchType;
extern PyTypeObject FmiStepperType;
extern PyTypeObject StepPlanType;
extern PyTypeObject StepTapType;
extern PyTypeObject TrackingErrorsType;
extern PyTypeObject RateWatchType;
extern PyTypeObject UdpPortType;
extern PyTypeObject PortSenderType;
extern PyTypeObject PaceClockType;
extern PyTypeObject SyncFrameType;
extern PyTypeObject SyncWaitType;
extern PyTypeObject NodeCycleType;
extern Py_ssize_t slot_offset[M_N];

PyObject *configure(PyObject *self, PyObject *args);
PyObject *make_message(PyObject *self, PyObject *args);
PyObject *new_message(PyObject *stamp, PyObject *ident, int extended, PyObject *data, PyObject *dlc, PyObject *channel,
                      int fd);
PyObject *close_budgets(PyObject *self, PyObject *buses);
PyObject *txnode_emit(TxNode *self, long long e);
long long decode_row_core(RxFrame *self, PyObject *msg, double *out, Py_ssize_t width);
int block_rows(PyObject *block, Py_buffer *b, const char *who);
PyObject *rxnode_receive(RxNode *self, long long t);
PyObject *format_frames(PyObject *self, PyObject *args);
PyObject *pack_frames(PyObject *self, PyObject *frames);
PyObject *unpack_frames(PyObject *self, PyObject *args);
PyObject *snapshot(PyObject *self, PyObject *args);
PyObject *pack_messages(PyObject *self, PyObject *args);
PyObject *decode_frames(PyObject *self, PyObject *args);
PyObject *parse_rows(PyObject *self, PyObject *args);
int fmistepper_step(FmiStepper *self, double t, double h);
int steptap_run(PyObject *tap, long long k, long long t);
int steptap_strings(void);
PyObject *exp_square(PyObject *self, PyObject *args);
PyObject *hmac_sha256(PyObject *self, PyObject *args);
int portsender_send(PyObject *sender, PyObject *msg);
int udpport_pump(PyObject *port, long long t_ns);
int outbox_init(Outbox *o);
void outbox_free(Outbox *o);
int outbox_schedule(Outbox *o, int i, long every);
int outbox_flush(Outbox *o, int fd);
PyObject *sleep_until(PyObject *self, PyObject *arg);
PyObject *txframe_message(PyObject *frame, const double *vals, Py_ssize_t n, PyObject *stamp, PyObject *channel);
int udpport_send(PyObject *port, PyObject *msg, int account);
int udpport_flush(PyObject *port, long long step);
long long paceclock_wait(PyObject *clock, long long k);
long long paceclock_miss(PyObject *clock);
int syncframe_step(PyObject *sync, long long k, long long t);
int syncwait_step(PyObject *wait, long long k, long long t);
int rxframe_accept_wire(PyObject *rx, PyObject *data);
long udpport_pump_wait(PyObject *port, double stamp, long long timeout_ns);

#endif
