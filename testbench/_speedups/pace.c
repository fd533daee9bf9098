/* pace.c: a paced loop's wait for its deadlines and what the thread did between two, in C.
   Python twin: testbench/hil/pacing.py (Pacer.wait on the real Machine: the sleep, the spin, the
   histograms, StepAccount's readings).

   PaceClock(period_ns, spin_ns, miss_ns, jitter_bins, late_bins, starts): jitter_bins and late_bins are the
   int64 bins of two pacing._Histogram (1 us each, the last one "above"), starts an int64 array
   that takes the first starts (ns after t0).  start(first_step) starts the clock now as deadline
   first_step (the account's readings taken, the overshoot the full spin).  wait(k) -> late ns:
   sleeps (clock_nanosleep, TIMER_ABSTIME, the GIL released) to spin_now before deadline k =
   t0 + k period, spins to it, and measures: the thread's CPU clock, its run delay
   (/proc/thread-self/schedstat), its page faults (getrusage RUSAGE_THREAD) since the last wait,
   the jitter and lateness into the bins, every 50th step the machine's steal ticks (/proc/stat).
   A second wait(k) of the same k waits no more and returns the same lateness (a stretch's tap
   waited, then Python's hook asks).  What Python's account of a late step needs is in the
   members: prev_start, entered, now, deadline, cpu_ns, delay_ns, minflt, majflt, steal_ticks,
   steal_step.  Nothing here allocates a Python object in wait but its return. */
#include "speedups.h"
#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#define PACE_STEAL_EVERY 50  /* pacing.STEAL_EVERY */
#define PACE_MARGIN_NS 25000 /* pacing.SPIN_MARGIN_NS */

typedef struct {
    PyObject_HEAD
    long long period, spin, miss, t0, overshoot, steps;
    long long prev_start, last_start; /* -1: none */
    long long waited, late, entered, now, deadline;
    long long cpu0, delay0, minflt0, majflt0;   /* the last readings */
    long long cpu_ns, delay_ns, minflt, majflt; /* since the reading before: the last wait's step */
    long long steal_ticks, steal_step, jitter_n, late_n, n_starts;
    double jitter_max, late_max;
    int overran, schedstat, stat;
    Py_buffer jitter, late_bins, starts;
    int have_jitter, have_late, have_starts;
} PaceClock;

static long long mono_ns(clockid_t c) {
    struct timespec ts;
    clock_gettime(c, &ts);
    return (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* the thread's run delay so far (schedstat's second field), 0 where unknown */
static long long run_delay(int fd) {
    char buf[128];
    if (fd < 0) return 0;
    ssize_t n = pread(fd, buf, sizeof buf - 1, 0);
    if (n <= 0) return 0;
    buf[n] = 0;
    char *end;
    strtoll(buf, &end, 10);
    return strtoll(end, NULL, 10);
}

/* the machine's steal ticks (/proc/stat's first line, its eighth number), 0 where unknown */
static long long steal_of(int fd) {
    char buf[256];
    if (fd < 0) return 0;
    ssize_t n = pread(fd, buf, sizeof buf - 1, 0);
    if (n <= 0) return 0;
    buf[n] = 0;
    char *p = buf;
    while (*p && *p != ' ') p++; /* ("cpu") */
    long long v = 0;
    for (int i = 0; i < 8; i++) {
        char *end;
        v = strtoll(p, &end, 10);
        if (end == p) return 0;
        p = end;
    }
    return v;
}

static void pace_read(PaceClock *self, long long *cpu, long long *delay, long long *minflt, long long *majflt) {
    struct rusage ru;
    *cpu = mono_ns(CLOCK_THREAD_CPUTIME_ID);
    *delay = run_delay(self->schedstat);
    if (getrusage(RUSAGE_THREAD, &ru) == 0) {
        *minflt = ru.ru_minflt;
        *majflt = ru.ru_majflt;
    } else {
        *minflt = *majflt = 0;
    }
}

static void bins_add(Py_buffer *b, long long *n, double *max, double us) {
    Py_ssize_t limit = b->len / 8 - 1;
    *n += 1;
    if (us > *max) *max = us;
    Py_ssize_t i = (Py_ssize_t)us;
    ((long long *)b->buf)[i < limit ? i : limit] += 1;
}

/* wait(k) as above; -1 with an exception set (a signal's handler raised) */
long long paceclock_wait(PyObject *obj, long long k) {
    PaceClock *self = (PaceClock *)obj;
    if (k == self->waited) return self->late;
    long long deadline = self->t0 + k * self->period, now, entered;
    int interrupted = 0;
    Py_BEGIN_ALLOW_THREADS
    entered = now = mono_ns(CLOCK_MONOTONIC);
    self->overran = now > deadline;
    long long spin = self->overshoot + PACE_MARGIN_NS;
    if (spin > self->spin) spin = self->spin;
    if (deadline - now > spin) {
        long long until = deadline - spin;
        struct timespec ts = {.tv_sec = (time_t)(until / 1000000000LL), .tv_nsec = (long)(until % 1000000000LL)};
        int r;
        while ((r = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL)) == EINTR) {
            interrupted = 1; /* (Python's handler runs after the step: the loop checks signals) */
        }
        now = mono_ns(CLOCK_MONOTONIC);
        if (spin) {
            long long over = now - deadline + spin;
            if (over > self->spin) over = self->spin;
            long long decayed = self->overshoot - (self->overshoot >> 6);
            self->overshoot = over > decayed ? over : decayed;
        }
    }
    while (now < deadline) now = mono_ns(CLOCK_MONOTONIC);
    long long cpu, delay, minflt, majflt;
    pace_read(self, &cpu, &delay, &minflt, &majflt);
    self->cpu_ns = cpu - self->cpu0, self->delay_ns = delay - self->delay0;
    self->minflt = minflt - self->minflt0, self->majflt = majflt - self->majflt0;
    self->cpu0 = cpu, self->delay0 = delay, self->minflt0 = minflt, self->majflt0 = majflt;
    if (k % PACE_STEAL_EVERY == 0) {
        self->steal_ticks = steal_of(self->stat);
        self->steal_step = k;
    }
    Py_END_ALLOW_THREADS
    (void)interrupted;
    long long late = now - deadline;
    if (self->last_start >= 0) {
        long long j = now - self->last_start - self->period;
        bins_add(&self->jitter, &self->jitter_n, &self->jitter_max, (double)(j < 0 ? -j : j) / 1e3);
    }
    bins_add(&self->late_bins, &self->late_n, &self->late_max, (double)late / 1e3);
    if (self->n_starts < self->starts.len / 8) ((long long *)self->starts.buf)[self->n_starts++] = now - self->t0;
    self->prev_start = self->last_start;
    self->last_start = now;
    self->entered = entered, self->now = now, self->deadline = deadline;
    self->steps += 1;
    self->waited = k;
    self->late = late;
    return late;
}

long long paceclock_miss(PyObject *obj) { return ((PaceClock *)obj)->miss; }

static int PaceClock_traverse(PaceClock *self, visitproc visit, void *arg) {
    TB_VISIT_BUFFER(self->jitter, self->have_jitter);
    TB_VISIT_BUFFER(self->late_bins, self->have_late);
    TB_VISIT_BUFFER(self->starts, self->have_starts);
    return 0;
}

static int PaceClock_clear(PaceClock *self) {
    tb_release_buffer(&self->jitter, &self->have_jitter);
    tb_release_buffer(&self->late_bins, &self->have_late);
    tb_release_buffer(&self->starts, &self->have_starts);
    if (self->schedstat >= 0) close(self->schedstat);
    if (self->stat >= 0) close(self->stat);
    self->schedstat = self->stat = -1;
    return 0;
}

TB_GC_DEALLOC(PaceClock)

static PyObject *PaceClock_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    (void)args, (void)kw; /* (init parses them) */
    PaceClock *self = (PaceClock *)type->tp_alloc(type, 0);
    if (self) self->schedstat = self->stat = -1;
    return (PyObject *)self;
}

static int PaceClock_init(PaceClock *self, PyObject *args, PyObject *kw) {
    (void)kw; /* (the C-API signature's) */
    PyObject *jitter, *late, *starts;
    long long period, spin, miss;
    if (!PyArg_ParseTuple(args, "LLLOOO", &period, &spin, &miss, &jitter, &late, &starts)) return -1;
    PaceClock_clear(self);
    if (period <= 0 || spin < 0 || miss <= 0) {
        PyErr_SetString(PyExc_ValueError, "PaceClock: a period > 0, a spin >= 0 and a miss > 0 ns");
        return -1;
    }
    self->period = period, self->spin = spin, self->miss = miss;
    if (tb_view8(jitter, &self->jitter, &self->have_jitter, "q", 1, "PaceClock", "jitter_bins") < 0 ||
        tb_view8(late, &self->late_bins, &self->have_late, "q", 1, "PaceClock", "late_bins") < 0 ||
        tb_view8(starts, &self->starts, &self->have_starts, "q", 0, "PaceClock", "starts") < 0)
        return -1;
    self->schedstat = open("/proc/thread-self/schedstat", O_RDONLY | O_CLOEXEC);
    self->stat = open("/proc/stat", O_RDONLY | O_CLOEXEC);
    self->waited = self->prev_start = self->last_start = -1;
    return 0;
}

static PyObject *PaceClock_start(PaceClock *self, PyObject *arg) {
    long long first = PyLong_AsLongLong(arg);
    if (first == -1 && PyErr_Occurred()) return NULL;
    if (!self->have_starts) return PyErr_Format(PyExc_RuntimeError, "PaceClock: not initialised");
    self->steps = first;
    self->overshoot = self->spin;
    self->jitter_n = self->late_n = self->n_starts = 0;
    self->jitter_max = self->late_max = 0.0;
    memset(self->jitter.buf, 0, (size_t)self->jitter.len);
    memset(self->late_bins.buf, 0, (size_t)self->late_bins.len);
    self->waited = self->prev_start = self->last_start = -1;
    pace_read(self, &self->cpu0, &self->delay0, &self->minflt0, &self->majflt0);
    self->steal_ticks = steal_of(self->stat);
    self->steal_step = 0;
    self->t0 = mono_ns(CLOCK_MONOTONIC) - first * self->period; /* (last: the set-up is off the clock) */
    Py_RETURN_NONE;
}

static PyObject *PaceClock_wait(PaceClock *self, PyObject *arg) {
    long long k = PyLong_AsLongLong(arg);
    if (k == -1 && PyErr_Occurred()) return NULL;
    if (!self->have_starts) return PyErr_Format(PyExc_RuntimeError, "PaceClock: not initialised");
    if (k < 0 || k > (LLONG_MAX - self->t0) / self->period) return PyErr_Format(PyExc_ValueError, "PaceClock.wait: step %lld", k);
    long long late = paceclock_wait((PyObject *)self, k);
    if (PyErr_CheckSignals() < 0) return NULL;
    return PyLong_FromLongLong(late);
}

static PyObject *PaceClock_steal(PaceClock *self, PyObject *Py_UNUSED(ignored)) {
    return PyLong_FromLongLong(steal_of(self->stat));
}

static PyMethodDef PaceClock_methods[] = {
    {"start", (PyCFunction)PaceClock_start, METH_O, "start(first_step): the clock starts now, as that step's deadline"},
    {"wait", (PyCFunction)PaceClock_wait, METH_O, "wait(k) -> late ns: to deadline k, measured (see the source)"},
    {"steal", (PyCFunction)PaceClock_steal, METH_NOARGS, "steal() -> the machine's steal ticks now"},
    {NULL, NULL, 0, NULL},
};

#define PACE_RO(name, type, field, doc) {name, type, offsetof(PaceClock, field), READONLY, doc}
static PyMemberDef PaceClock_members[] = {
    PACE_RO("t0_ns", T_LONGLONG, t0, "deadline 0 (ns of CLOCK_MONOTONIC, time.perf_counter_ns's clock)"),
    PACE_RO("period_ns", T_LONGLONG, period, "the period"),
    PACE_RO("miss_ns", T_LONGLONG, miss, "a start this late is a deadline miss"),
    PACE_RO("steps", T_LONGLONG, steps, "the steps counted: the first step and one a wait"),
    PACE_RO("overshoot_ns", T_LONGLONG, overshoot, "the sleeps' recent overshoot (a decaying peak)"),
    PACE_RO("waited", T_LONGLONG, waited, "the step the last wait was for (-1: none)"),
    PACE_RO("late", T_LONGLONG, late, "its lateness, ns"),
    PACE_RO("overran", T_INT, overran, "whether the work before the last wait ran past its deadline"),
    PACE_RO("prev_start", T_LONGLONG, prev_start, "the start before the last one (-1: none)"),
    PACE_RO("entered", T_LONGLONG, entered, "when the last wait was entered"),
    PACE_RO("now", T_LONGLONG, now, "the last start"),
    PACE_RO("deadline", T_LONGLONG, deadline, "the last deadline"),
    PACE_RO("cpu_ns", T_LONGLONG, cpu_ns, "the thread's CPU time between the last two waits"),
    PACE_RO("delay_ns", T_LONGLONG, delay_ns, "its run delay between them"),
    PACE_RO("minflt", T_LONGLONG, minflt, "its minor page faults between them"),
    PACE_RO("majflt", T_LONGLONG, majflt, "its major page faults between them"),
    PACE_RO("steal_ticks", T_LONGLONG, steal_ticks, "the steal ticks at steal_step"),
    PACE_RO("steal_step", T_LONGLONG, steal_step, "the step they were read at (every 50th)"),
    PACE_RO("jitter_n", T_LONGLONG, jitter_n, "the jitter histogram's count"),
    PACE_RO("late_n", T_LONGLONG, late_n, "the lateness histogram's count"),
    PACE_RO("jitter_max", T_DOUBLE, jitter_max, "the largest jitter, us"),
    PACE_RO("late_max", T_DOUBLE, late_max, "the largest lateness, us"),
    PACE_RO("n_starts", T_LONGLONG, n_starts, "the starts written into starts"),
    {NULL, 0, 0, 0, NULL},
};

PyTypeObject PaceClockType = {
    TB_GC_TYPE_NO_NEW(PaceClock, "PaceClock(period_ns, spin_ns, miss_ns, jitter_bins, late_bins, starts): a paced loop's deadlines (see the source)."),
    .tp_new = PaceClock_new,
    .tp_init = (initproc)PaceClock_init,
    .tp_methods = PaceClock_methods,
    .tp_members = PaceClock_members,
};
