/* Glue shared by both FMI versions: instance lifecycle checks and variable access by value
 * reference, the part of the glue that calls the model (model_reset, model_do_step, ...).  What
 * the model calls back is model_services.c's.  Included by fmi2_glue.c and fmi3_glue.c (one
 * translation unit per FMU binary, so nothing here is exported). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "model.h"
#include "model_services.c"

/* String and Binary parameters: their start bytes, their length in r[]. */
static void bytes_reset(ModelInstance *m) {
    unsigned int k;
    for (k = 0; k < N_REALS; k++) {
        int slot = VAR_BYTES[k];
        if (slot < 0) continue;
        memcpy(m->bytes[slot], BYTES_START[slot], BYTES_START_LEN[slot]);
        m->bytes[slot][BYTES_START_LEN[slot]] = 0;
        m->r[k] = (double)BYTES_START_LEN[slot];
    }
}

static ModelInstance *instance_new(const char *name, const char *token, ModelLogger logger, void *env, int logging_on) {
    ModelInstance *m;
    if (!token || strcmp(token, MODEL_TOKEN) != 0) {
        /* Cannot log through the instance yet; the importer sees NULL. */
        return NULL;
    }
    m = (ModelInstance *)calloc(1, sizeof *m);
    if (!m) return NULL;
    snprintf(m->instance_name, sizeof m->instance_name, "%s", name ? name : "");
    m->logger = logger;
    m->env = env;
    m->logging_on = logging_on;
    memcpy(m->r, VAR_START, sizeof m->r);
    bytes_reset(m);
    m->time = 0.0;
    m->lifecycle = STATE_INSTANTIATED;
    model_reset(m);
    return m;
}

static void instance_reset(ModelInstance *m) {
    memcpy(m->r, VAR_START, sizeof m->r);
    bytes_reset(m);
    m->time = 0.0;
    m->lifecycle = STATE_INSTANTIATED;
    model_reset(m);
}

/* Checks that a call is allowed in the current lifecycle state; logs the reason if not. */
static int allowed(ModelInstance *m, const char *call, int states) {
    if (!m) return 0;
    if (m->lifecycle & states) return 1;
    model_error(m, "%s is not allowed in lifecycle state %d", call, m->lifecycle);
    return 0;
}

/* How many values a value reference stands for: 1 for a scalar, for an array the current value
 * of its structural parameter (of both, a matrix's rows and columns). */
static size_t count_of(const ModelInstance *m, unsigned int k) {
    if (k == VR_TIME || VAR_DIM[k] < 0) return 1;
    return (size_t)m->r[VAR_DIM[k]] * (VAR_DIM2[k] < 0 ? 1 : (size_t)m->r[VAR_DIM2[k]]);
}

/* Every value reference names a variable of one of the types in mask (time is a Float64), and
 * together they stand for nvalues values. */
static int check_types(ModelInstance *m, const char *call, const unsigned int vr[], size_t nvr, unsigned mask,
                       size_t nvalues) {
    size_t i, total = 0;
    for (i = 0; i < nvr; i++) {
        unsigned int k = vr[i];
        if (k == VR_TIME && (mask & TYPE_BIT(TYPE_FLOAT64))) {
            total++;
            continue;
        }
        if (k >= N_REALS || VAR_DIM[k] == -2) {
            model_error(m, "%s: unknown value reference %u", call, k);
            return 0;
        }
        if (!(mask & TYPE_BIT(VAR_TYPE[k]))) {
            model_error(m, "%s: value reference %u is a variable of another type", call, k);
            return 0;
        }
        total += count_of(m, k);
    }
    if (total != nvalues) {
        model_error(m, "%s: %zu values given for value references that hold %zu", call, nvalues, total);
        return 0;
    }
    return 1;
}

/* Set: parameters only before the end of initialization, inputs until terminated, outputs never. */
static int settable(ModelInstance *m, const char *call, unsigned int k) {
    if (k >= N_REALS) {
        model_error(m, "%s: unknown value reference %u", call, k);
        return 0;
    }
    switch (VAR_CAUSALITY[k]) {
    case CAUSALITY_STRUCTURAL:
        if (!(m->lifecycle & (STATE_INSTANTIATED | STATE_CONFIGURATION))) {
            model_error(m, "%s: structural parameter (value reference %u) is set in configuration mode only", call, k);
            return 0;
        }
        return 1;
    case CAUSALITY_PARAMETER:
        if (!(m->lifecycle & (STATE_INSTANTIATED | STATE_INITIALIZATION))) {
            model_error(m, "%s: parameter (value reference %u) is fixed after initialization", call, k);
            return 0;
        }
        return 1;
    case CAUSALITY_INPUT:
        if (m->lifecycle & STATE_CONFIGURATION) {
            model_error(m, "%s: input (value reference %u) is not set in configuration mode", call, k);
            return 0;
        }
        return 1;
    default:
        model_error(m, "%s: value reference %u is not an input or parameter", call, k);
        return 0;
    }
}

/* A structural parameter's value: an integer from 0 to its maximum. */
static int fits(ModelInstance *m, const char *call, unsigned int k, double v) {
    if (VAR_CAUSALITY[k] != CAUSALITY_STRUCTURAL) return 1;
    if (v >= 0 && v <= VAR_MAX[k] && v == (double)(long long)v) return 1;
    model_error(m, "%s: structural parameter (value reference %u) must be an integer from 0 to %g, got %g", call, k,
                VAR_MAX[k], v);
    return 0;
}

/* Every value reference names a String (or a Binary, as type says) variable. */
static int check_bytes(ModelInstance *m, const char *call, const unsigned int vr[], size_t nvr, int type, size_t nvalues) {
    size_t i;
    if (nvalues != nvr) {
        model_error(m, "%s: %zu values given for %zu value references", call, nvalues, nvr);
        return 0;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_REALS || VAR_BYTES[vr[i]] < 0 || VAR_TYPE[vr[i]] != type) {
            model_error(m, "%s: value reference %u is not a %s variable", call, vr[i], type == TYPE_STRING ? "String" : "Binary");
            return 0;
        }
    }
    return 1;
}

static ModelStatus set_bytes(ModelInstance *m, const char *call, unsigned int k, const void *data, size_t n) {
    int slot = VAR_BYTES[k];
    if (!settable(m, call, k)) return MODEL_ERROR;
    if (n > BYTES_MAX[slot]) {
        model_error(m, "%s: value reference %u takes at most %u bytes, got %zu", call, k, BYTES_MAX[slot], n);
        return MODEL_ERROR;
    }
    if (n) memcpy(m->bytes[slot], data, n);
    m->bytes[slot][n] = 0;
    m->r[k] = (double)n;
    return MODEL_OK;
}

static ModelStatus set_reals(ModelInstance *m, const char *call, const unsigned int vr[], size_t nvr, const double value[],
                             size_t nvalues) {
    size_t i, e, j = 0;
    if (!check_types(m, call, vr, nvr, TYPE_BIT(TYPE_FLOAT64), nvalues)) return MODEL_ERROR;
    for (i = 0; i < nvr; i++) {
        size_t n = count_of(m, vr[i]);
        if (!settable(m, call, vr[i])) return MODEL_ERROR;
        for (e = 0; e < n; e++) m->r[vr[i] + e] = value[j++];
    }
    return MODEL_OK;
}

/* Before a get in initialization or step mode: the outputs computed from the current inputs. */
static ModelStatus prepare_get(ModelInstance *m) {
    if (m->lifecycle & (STATE_INITIALIZATION | STATE_STEP | STATE_EVENT)) return model_calculate(m);
    return MODEL_OK;
}

static ModelStatus get_reals(ModelInstance *m, const char *call, const unsigned int vr[], size_t nvr, double value[],
                             size_t nvalues) {
    size_t i, e, j = 0;
    ModelStatus s;
    if (!check_types(m, call, vr, nvr, TYPE_BIT(TYPE_FLOAT64), nvalues)) return MODEL_ERROR;
    s = prepare_get(m);
    if (s > MODEL_WARNING) return s;
    for (i = 0; i < nvr; i++) {
        if (vr[i] == VR_TIME) {
            value[j++] = m->time;
            continue;
        }
        for (e = 0; e < count_of(m, vr[i]); e++) value[j++] = m->r[vr[i] + e];
    }
    return MODEL_OK;
}

/* The typed get and set functions of both glues: GET(x) turns the double x into the FMI type,
 * SET(v) an FMI value into the double stored. */
#define TYPED_GET_BODY(call, mask, GET)                                        \
    size_t i, e, j = 0;                                                        \
    ModelStatus s;                                                             \
    if (!check_types(M, call, vr, nvr, (mask), nvalues)) return MODEL_ERROR;   \
    s = prepare_get(M);                                                        \
    if (s > MODEL_WARNING) return s;                                           \
    for (i = 0; i < nvr; i++)                                                  \
        for (e = 0; e < count_of(M, vr[i]); e++) values[j++] = GET(M->r[vr[i] + e]); \
    return MODEL_OK;
#define TYPED_SET_BODY(call, mask, SET)                                        \
    size_t i, e, j = 0;                                                        \
    if (!check_types(M, call, vr, nvr, (mask), nvalues)) return MODEL_ERROR;   \
    for (i = 0; i < nvr; i++) {                                                \
        size_t n = count_of(M, vr[i]);                                         \
        if (!settable(M, call, vr[i])) return MODEL_ERROR;                     \
        for (e = 0; e < n; e++) {                                              \
            double v = SET(values[j]);                                         \
            if (!fits(M, call, vr[i], v)) return MODEL_ERROR;                  \
            M->r[vr[i] + e] = v;                                               \
            j++;                                                               \
        }                                                                      \
    }                                                                          \
    return MODEL_OK;

static ModelStatus exit_initialization(ModelInstance *m) {
    ModelStatus s = model_initialize(m);
    if (s > MODEL_WARNING) {
        m->lifecycle = STATE_ERROR;
        return s;
    }
    m->lifecycle = STATE_STEP;
    return s;
}

static ModelStatus do_step(ModelInstance *m, double t, double h) {
    ModelStatus s;
    if (!(h > 0.0)) {
        model_error(m, "doStep: communication step size must be > 0, got %g", h);
        return MODEL_ERROR;
    }
    if (fabs(t - m->time) > 1e-9 * (1.0 + fabs(t))) {
        model_error(m, "doStep: current communication point %.17g differs from the FMU time %.17g", t, m->time);
        return MODEL_ERROR;
    }
    s = model_do_step(m, t, h);
    if (s > MODEL_WARNING) {
        m->lifecycle = STATE_ERROR;
        return s;
    }
    m->time = t + h;
    return s;
}

/* FMU state: the model part of the instance (values, time, private state), written once for both
 * FMI versions; the glue's Get/Set/Free/Serialize calls are thin wrappers of these.  The one
 * difference the standards make: FMI 2's fmi2DeSerializeFMUstate may be handed a state to overwrite
 * (reuse_given), FMI 3's fmi3DeserializeFMUState always returns a new one. */
typedef struct {
    double r[N_REALS];
    double time;
    ModelState state;
    int lifecycle;
} FmuStateBlob;

/* fmiNGetFMUstate: a copy of the instance's state, into *state if it holds one (an earlier copy to
 * overwrite), else new.  The Get, Set and Size calls of both versions are these, status and all. */
static ModelStatus state_get(ModelInstance *m, void **state) {
    FmuStateBlob *s;
    if (!m || !state) return MODEL_ERROR;
    s = *state ? (FmuStateBlob *)*state : (FmuStateBlob *)malloc(sizeof *s);
    *state = s;
    if (!s) return MODEL_ERROR;
    memcpy(s->r, m->r, sizeof s->r);
    s->time = m->time;
    s->state = m->state;
    s->lifecycle = m->lifecycle;
    return MODEL_OK;
}

static ModelStatus state_set(ModelInstance *m, const void *blob) {
    const FmuStateBlob *s = (const FmuStateBlob *)blob;
    if (!m || !s) return MODEL_ERROR;
    memcpy(m->r, s->r, sizeof m->r);
    m->time = s->time;
    m->state = s->state;
    m->lifecycle = s->lifecycle;
    return MODEL_OK;
}

static void state_free(void **state) {
    if (state) { free(*state); *state = NULL; }
}

static ModelStatus state_size(size_t *size) {
    if (!size) return MODEL_ERROR;
    *size = sizeof(FmuStateBlob);
    return MODEL_OK;
}

/* The state's bytes into out (size must be state_size()); fn names the FMI call for the message. */
static ModelStatus state_serialize(ModelInstance *m, const void *state, unsigned char *out, size_t size, const char *fn) {
    if (size != sizeof(FmuStateBlob) || !state || !out) {
        if (m) model_error(m, "%s: expected %zu bytes and a state, got %zu", fn, sizeof(FmuStateBlob), size);
        return MODEL_ERROR;
    }
    memcpy(out, state, size);
    return MODEL_OK;
}

/* A state from bytes: into *state when reuse_given and *state is not NULL (FMI 2), else a new one. */
static ModelStatus state_deserialize(ModelInstance *m, const unsigned char *in, size_t size, void **state,
                                     int reuse_given, const char *fn) {
    if (size != sizeof(FmuStateBlob) || !in || !state) {
        if (m) model_error(m, "%s: expected %zu bytes, got %zu", fn, sizeof(FmuStateBlob), size);
        return MODEL_ERROR;
    }
    if (!(reuse_given && *state)) *state = malloc(size);
    if (!*state) return MODEL_ERROR;
    memcpy(*state, in, size);
    return MODEL_OK;
}
