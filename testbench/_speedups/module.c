/* testbench._speedups: the per-step hot paths of a run (and of reading its log back), in C (module.c: the module itself).

Each function here has a Python twin that stays the reference (each file's header names it);
tests/test_speedups.py checks that the two give the same bytes (a C path without such a test,
in testbench/speedups.py's registry, fails it), and TESTBENCH_PURE_PYTHON=1 runs the twins instead.  What lives here:

  BusBudget     the base of a network bus: its bit budget per step and counts
  TxFrame       a frame a CAN node sends: its layout from the DBC, counter, on-change state
  TxNode        a node's transmit hook: encodes its due frames straight from its output buffer,
                makes the python-can Messages and puts them on the lockstep bus (or calls the
                handle's send)
  RxFrame       a frame a node receives: decode, end-to-end checks, write into the input buffer
  RxNode        a node's receive hook: drains its handles through its RxFrames, then the watchdog
  format_frames the /can/frames JSON of a batch of frames
  pack_frames,  a batch of frames as bytes for the log's child process, and back
  unpack_frames
  pack_messages MCAP Message records appended to a chunk buffer, with the message index
  snapshot,     the per-step JSON topics (joint states, FMU I/O, named signals) batched: a step's
  RowBatch      values copied into a row, orjson's text of the rows cut into messages by templates
                (RowTemplate, RowCells), written straight into the chunk by pack_messages
  FmiStepper    set inputs, do step, get outputs of an FMU in one call (FMI 2 and 3), the other
                port types' calls too
  UdpPort,      a shared bus on testbench's udp transport (udp.c): every datagram waiting taken
  PortSender    in one call (recvmmsg) and routed to the local queues, a step's frames sent as
                one datagram to each peer (sendmmsg)
  sleep_until   the wait for an absolute deadline (clock.c: clock_nanosleep, TIMER_ABSTIME)
  PaceClock     a paced loop's deadlines: the wait, its spin, the jitter and lateness histograms
                and what the thread did between two starts (pace.c)
  SyncFrame     the plant side's end of a rehearsal's step: the bus-load window, the late
                commands, SYNC with the step's frames (sync.c)
  SyncWait      a node's wait for the plant side's SYNC before its step (sync.c)
  NodeCycle     the controller node's loop: its frames taken, its FMU stepped on SYNC, its
                commands sent at once (nodecycle.c)
  StepPlan      one master step: each due component's receive, input copies, step, transmit;
                run(): a stretch of steps in one call, the hooks' taps between them
  StepTap       a hook's per-step part in a stretch: the log's row, the monitors' tests, the
                bus budgets (testbench/loops.py)
  RateWatch     the joints whose tracking-error rate v - v_target changed sign (the oscillation
                monitor's per-sample test, testbench/monitors.py)
  TrackingErrors the tracking monitor's per-sample arithmetic (testbench/metrics.py)
  exp_square    the exp-square trajectory's outputs (testbench/components/trajectory.py)
  parse_rows    a log read back: one topic's JSON rows (the joint states) into a float64 array

Anything unusual (a non-finite or saturated value, a spent bit budget, an unknown ID, a bad DLC,
checksum or counter) is handed back to the Python code, which does what it always did.  Times are
integer nanoseconds except python-can timestamps (seconds, as python-can has them).

The source is split by domain, each file's header naming its Python twin:
  can.c       CAN messages, layouts, SecOC, the E2E CRC, bit budgets, signals (what tx.c and rx.c share)
  tx.c        TxFrame/TxNode
  rx.c        RxFrame/RxNode
  udp.c       UdpPort/PortSender: a shared bus on the udp transport
  outbox.c    a udp port's outgoing side: a datagram a peer, held for a peer not due
  clock.c     sleep_until
  pace.c      PaceClock
  sync.c      SyncFrame, SyncWait
  nodecycle.c NodeCycle
  rows.c      the log: the per-step JSON topics, MCAP Message records
  frames.c    the log: /can/frames JSON, /can/signals rows
  reading.c   the log read back: parse_rows
  fmi.c       FmiStepper
  step.c      StepPlan
  taps.c      StepTap
  monitors.c  TrackingErrors, RateWatch, exp_square
  module.c    the crash message, all_finite, the module's table and init
  speedups.h  what two files share; pytype.h, what every type shares (traverse, clear, dealloc,
              the type object's fixed fields)
  unity.c     all of them as the one translation unit setup.py compiles
*/
#include "speedups.h"

/* A process killed by a fatal signal (an FMU's segfault, abort, stack overflow) says so in one
   line before it dies, instead of nothing: async-signal-safe write(2) of a message fixed
   beforehand, then the default action (the exit status still names the signal). */
static char crash_text[1024];
static size_t crash_len;
static char crash_stack[1 << 16];  /* the handler's own stack: a stack overflow left none */

static void crash_handler(int sig) {
    static const char *names[] = {[SIGSEGV] = "SIGSEGV", [SIGBUS] = "SIGBUS", [SIGFPE] = "SIGFPE",
                                  [SIGILL] = "SIGILL", [SIGABRT] = "SIGABRT"};
    const char *name = (sig > 0 && sig < (int)(sizeof names / sizeof *names) && names[sig]) ? names[sig] : "a signal";
    ssize_t w = write(2, "testbench: killed by ", 21);
    w = write(2, name, strlen(name));
    w = write(2, crash_text, crash_len);
    (void)w;
    signal(sig, SIG_DFL);
    raise(sig);
}

static PyObject *install_crash_message(PyObject *self, PyObject *arg) {
    (void)self;  /* (the C-API signature's) */
    Py_ssize_t n;
    const char *text = PyUnicode_AsUTF8AndSize(arg, &n);
    if (!text) return NULL;
    if ((size_t)n >= sizeof crash_text) n = sizeof crash_text - 1;
    memcpy(crash_text, text, n);
    crash_len = (size_t)n;
    stack_t ss = {.ss_sp = crash_stack, .ss_size = sizeof crash_stack, .ss_flags = 0};
    sigaltstack(&ss, NULL);
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = crash_handler;
    sa.sa_flags = SA_ONSTACK | SA_RESETHAND;
    sigemptyset(&sa.sa_mask);
    int sigs[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};
    for (size_t i = 0; i < sizeof sigs / sizeof *sigs; i++) sigaction(sigs[i], &sa, NULL);
    Py_RETURN_NONE;
}

/* all_finite(values): whether every element of a contiguous float64 array is finite: the
 * master's end-of-step check (its Python twin: math.isfinite(values.dot(zeros)), NaN and
 * infinity alike making the dot product non-finite), at a fifth of numpy's call cost. */
static PyObject *all_finite(PyObject *self, PyObject *arg) {
    (void)self;  /* (the C-API signature's) */
    Py_buffer b;
    if (PyObject_GetBuffer(arg, &b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (b.itemsize != (Py_ssize_t)sizeof(double) || !b.format || strcmp(b.format, "d") != 0) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_TypeError, "all_finite: expected a contiguous float64 array");
        return NULL;
    }
    const double *x = (const double *)b.buf;
    Py_ssize_t n = b.len / (Py_ssize_t)sizeof(double);
    int ok = 1;
    for (Py_ssize_t i = 0; i < n; i++)
        if (!isfinite(x[i])) {
            ok = 0;
            break;
        }
    PyBuffer_Release(&b);
    return PyBool_FromLong(ok);
}

static PyMethodDef module_methods[] = {
    {"all_finite", all_finite, METH_O, "all_finite(values) -> bool: every element of a float64 array is finite"},
    {"install_crash_message", install_crash_message, METH_O,
     "install_crash_message(text): on a fatal signal, write 'testbench: killed by SIG...' + text to stderr"},
    {"configure", configure, METH_VARARGS, "configure(crc8_table, can.Message): once, before anything else"},
    {"make_message", make_message, METH_VARARGS, "make_message(timestamp, id, extended, data, dlc, channel)"},
    {"close_budgets", close_budgets, METH_O, "close_budgets(buses): close the step's bit budgets"},
    {"format_frames", format_frames, METH_VARARGS, "format_frames(frames, cache, quote)"},
    {"pack_frames", pack_frames, METH_O, "pack_frames(frames) -> (bytes, names): frames for the log's child"},
    {"unpack_frames", unpack_frames, METH_VARARGS, "unpack_frames(data, names) -> frames: pack_frames' inverse"},
    {"pack_messages", pack_messages, METH_VARARGS, "pack_messages(buf, index, channel_id, messages, start, limit)"},
    {"snapshot", snapshot, METH_VARARGS, "snapshot(block, row, t_ns, h_ns, k, sources): one step's row of JSON topics"},
    {"decode_frames", decode_frames, METH_VARARGS, "decode_frames(frames, decoders, templates, block): /can/signals rows"},
    {"parse_rows", parse_rows, METH_VARARGS, "parse_rows(messages, layout, out) -> bool: a topic's JSON rows into out"},
    {"hmac_sha256", hmac_sha256, METH_VARARGS, "hmac_sha256(key, data) -> bytes: the C HMAC-SHA256 (for the tests)"},
    {"exp_square", exp_square, METH_VARARGS, "exp_square(out, final, span, alpha, t): the trajectory's outputs"},
    {"sleep_until", sleep_until, METH_O, "sleep_until(deadline_ns): clock_nanosleep to an absolute CLOCK_MONOTONIC time"},
    {NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, .m_name = "testbench._speedups",
                                    .m_doc = "The per-step hot paths of a run in C (see the source's header).",
                                    .m_size = -1, .m_methods = module_methods};

PyMODINIT_FUNC PyInit__speedups(void) {
    PyTypeObject *types[] = {&BusBudgetType, &TxFrameType, &TxNodeType, &RxFrameType, &RxNodeType, &FmiStepperType,
                             &RateWatchType, &RowTemplateType, &StepPlanType, &TrackingErrorsType, &RowCellsType,
                             &RowBatchType, &UdpPortType, &PortSenderType, &StepTapType, &PaceClockType, &SyncFrameType, &SyncWaitType, &NodeCycleType};
    for (size_t i = 0; i < sizeof types / sizeof *types; i++)
        if (PyType_Ready(types[i]) < 0) return NULL;
    str_bits_left = PyUnicode_InternFromString("bits_left");
    str_frames = PyUnicode_InternFromString("frames");
    str_route = PyUnicode_InternFromString("_route");
    if (steptap_strings() < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    for (size_t i = 0; i < sizeof types / sizeof *types; i++) {
        Py_INCREF(types[i]);
        PyModule_AddObject(m, strrchr(types[i]->tp_name, '.') + 1, (PyObject *)types[i]);
    }
    return m;
}
