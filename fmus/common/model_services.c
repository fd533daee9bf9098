/* What a model may call (model.h's "Provided by the glue"): logging, its String and Binary
 * variables' bytes, the finite-parameters check.  Nothing here calls the model, so a model
 * (fmus/<model>/model.c, ecu.c) depends on this file and this file on no model: the glue calls
 * the model (model_common.c, fmi2_glue.c, fmi3_glue.c), the model calls these, and no circle
 * closes (tests/test_imports.py).  Included by model_common.c, in the glue's translation unit. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "model.h"

void model_log(ModelInstance *m, int status, const char *category, const char *fmt, ...) {
    char message[1024];
    va_list ap;
    if (!m->logger) return;
    if (status == MODEL_OK && !m->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(message, sizeof message, fmt, ap);
    va_end(ap);
    m->logger(m, status, category, message);
}

const unsigned char *model_bytes(const ModelInstance *m, unsigned int vr, size_t *len) {
    if (vr >= N_REALS || VAR_BYTES[vr] < 0) return NULL;
    if (len) *len = (size_t)m->r[vr];
    return m->bytes[VAR_BYTES[vr]];
}

#ifdef MODEL_EVENT_MODE
ModelStatus model_set_bytes(ModelInstance *m, unsigned int vr, const void *data, size_t n) {
    int slot = vr < N_REALS ? VAR_BYTES[vr] : -1;
    if (slot < 0 || n > BYTES_MAX[slot]) {
        model_error(m, "model_set_bytes: value reference %u is not a Binary of at least %zu bytes", vr, n);
        return MODEL_ERROR;
    }
    if (n) memcpy(m->bytes[slot], data, n);
    m->bytes[slot][n] = 0;
    m->r[vr] = (double)n;
    return MODEL_OK;
}
#endif

int model_parameters_finite(ModelInstance *m, int per_joint, int n, const unsigned int vrs[], const char *const names[]) {
    int i, j, count = per_joint ? NJ : 1;
    for (i = 0; i < n; i++)
        for (j = 0; j < count; j++) {
            double x = m->r[vrs[i] + j];
            if (!isfinite(x)) {
                if (per_joint) model_error(m, "parameter %s[%d] is %g: it must be finite", names[i], j + 1, x);
                else model_error(m, "parameter %s is %g: it must be finite", names[i], x);
                return 0;
            }
        }
    return 1;
}
