/* unity.c: the accelerator's files as one translation unit, which setup.py compiles.  The source
   is split by domain (module.c says which file holds what); the compiler still sees every call
   across files, as it did when they were one file: the step plan's calls into the nodes and the
   FMU stepper stay inlinable, so the split costs the hot path nothing.  Each file also compiles
   alone (tests/test_speedups.py), so none leans on another's static names. */
#include "can.c"
#include "tx.c"
#include "rx.c"
#include "rows.c"
#include "frames.c"
#include "reading.c"
#include "fmi.c"
#include "taps.c"
#include "step.c"
#include "monitors.c"
#include "outbox.c"
#include "udp.c"
#include "clock.c"
#include "pace.c"
#include "sync.c"
#include "nodecycle.c"
#include "module.c"
