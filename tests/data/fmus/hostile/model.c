/* hostile: a PD controller that misbehaves on purpose from time `at` on (see model.toml). */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <signal.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>
#include "model.h"

void model_reset(ModelInstance *m) { m->state.depth = 0; }

ModelStatus model_initialize(ModelInstance *m) { return model_calculate(m); }

ModelStatus model_calculate(ModelInstance *m) {
    const double *q = &m->r[VR_q], *v = &m->r[VR_v];
    m->r[VR_tau] = m->r[VR_kp] * (m->r[VR_q_target] - q[0]) + m->r[VR_kd] * (m->r[VR_v_target] - v[0]);
    return MODEL_OK;
}

/* volatile: the compiler must not turn the recursion into a loop; it never ends, on purpose (the
 * stack-overflow mode of a hostile FMU), which gcc rightly warns about */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Winfinite-recursion"
static int recurse(volatile int *depth) {
    volatile char frame[4096];
    frame[0] = (char)*depth;
    (*depth)++;
    return recurse(depth) + frame[0];
}
#pragma GCC diagnostic pop

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    int mode = (int)m->r[VR_mode], i;
    (void)h;
    if (t + 1e-12 >= m->r[VR_at]) {
        switch (mode) {
        case 1: { volatile int *p = NULL; *p = 1; break; }
        case 2: abort();
        case 3: return (ModelStatus)recurse(&m->state.depth);
        case 4: exit(3);
        case 5: for (;;) { struct timespec ts = {1, 0}; nanosleep(&ts, NULL); }
        case 6:
            for (i = 0; i < 200; i++) model_log(m, MODEL_WARNING, "logStatusWarning", "flood line %d at t=%g", i, t);
            break;
        case 7: model_error(m, "hostile: failing on purpose at t=%g", t); return MODEL_ERROR;
        case 9:  /* a child that outlives the step (a helper process an FMU starts), once */
            if (!m->state.depth) {
                m->state.depth = 1;
                if (fork() == 0) { struct timespec ts = {120, 0}; nanosleep(&ts, NULL); _exit(0); }
            }
            break;
        case 8: {
            double s = m->r[VR_sleep];
            struct timespec ts = {(time_t)s, (long)((s - floor(s)) * 1e9)};
            nanosleep(&ts, NULL);
            break;
        }
        default: break;
        }
    }
    return model_calculate(m);
}
