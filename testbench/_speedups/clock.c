/* clock.c: the wait for a deadline.  Python twin: testbench/hil/pacing.py (Machine.sleep_until's
   time.sleep of what is left).  sleep_until(deadline_ns) sleeps to an absolute time of
   CLOCK_MONOTONIC (the clock of time.perf_counter_ns and time.monotonic on Linux) with
   clock_nanosleep(TIMER_ABSTIME), the GIL released: the kernel wakes the thread at the deadline
   itself, so no "now + what is left" is computed late (a relative sleep measured after a
   preemption oversleeps by the preemption).  A signal ends the sleep early so that its Python
   handler runs (Ctrl-C, SIGTERM); the caller's loop sleeps again. */
#include "speedups.h"
#include <errno.h>
#include <time.h>

PyObject *sleep_until(PyObject *self, PyObject *arg) {
    (void)self;  /* (the C-API signature's) */
    long long deadline = PyLong_AsLongLong(arg);
    if (deadline == -1 && PyErr_Occurred()) return NULL;
    if (deadline < 0) { PyErr_SetString(PyExc_ValueError, "sleep_until: a deadline >= 0 ns"); return NULL; }
    struct timespec ts = {.tv_sec = (time_t)(deadline / 1000000000LL), .tv_nsec = (long)(deadline % 1000000000LL)};
    int r;
    Py_BEGIN_ALLOW_THREADS
    r = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
    Py_END_ALLOW_THREADS
    if (r == EINTR) {
        if (PyErr_CheckSignals() < 0) return NULL;
    } else if (r != 0) {
        errno = r;
        return PyErr_SetFromErrno(PyExc_OSError);
    }
    Py_RETURN_NONE;
}
