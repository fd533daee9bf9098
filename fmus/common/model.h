/* The interface between the shared FMI glue (fmi2_glue.c, fmi3_glue.c) and one
 * controller model (fmus/<model>/model.c).
 *
 * Every model variable is stored as doubles in the flat array r[] (whatever
 * its FMI type: VAR_TYPE); its value reference is the index of its first
 * element in r[].  An FMI 3 array sized by a structural parameter reserves
 * that parameter's maximum (MAX_<name>) of slots; VAR_DIM says how many are
 * in use (the parameter's current value); a matrix sized by two (rows, columns:
 * VAR_DIM, VAR_DIM2) reserves the product of their maxima and holds its
 * current rows x columns elements row-major from its first slot.  The layout (N_REALS, VR_* offsets,
 * causality and start tables) is generated per model and joint count into
 * "variables.h" by testbench.fmus from fmus/<model>/model.toml, so the C code
 * and modelDescription.xml cannot disagree. */
#ifndef TESTBENCH_MODEL_H
#define TESTBENCH_MODEL_H

#include <stdarg.h>
#include <stddef.h>

enum { CAUSALITY_PARAMETER = 0, CAUSALITY_INPUT = 1, CAUSALITY_OUTPUT = 2, CAUSALITY_LOCAL = 3, CAUSALITY_STRUCTURAL = 4 };
/* A variable's FMI type (VAR_TYPE, testbench.fmus.TYPES); whatever the type, its value is a double
 * in r[], converted by the glue at the typed get and set calls. */
enum {
    TYPE_FLOAT64 = 0, TYPE_FLOAT32, TYPE_INT8, TYPE_UINT8, TYPE_INT16, TYPE_UINT16, TYPE_INT32, TYPE_UINT32,
    TYPE_INT64, TYPE_UINT64, TYPE_BOOLEAN, TYPE_ENUMERATION, TYPE_STRING, TYPE_BINARY, TYPE_CLOCK
};
/* A Clock's interval (VAR_INTERVAL, testbench.fmubuild.CLOCK_INTERVALS). */
enum { INTERVAL_TRIGGERED = 0, INTERVAL_CONSTANT = 1, INTERVAL_COUNTDOWN = 2 };
#define TYPE_BIT(t) (1u << (t))

#include "variables.h"  /* generated: NJ, N_REALS, VR_*, VAR_CAUSALITY, VAR_START, MODEL_TOKEN */
#include "config.h"     /* per model: ModelState, the model's private state */
#ifdef MODEL_ECU
#include "ecu.h"        /* the ECU variant's frames and bookkeeping (testbench/ecubuild.py) */
#endif

typedef enum { MODEL_OK = 0, MODEL_WARNING = 1, MODEL_ERROR = 3 } ModelStatus;

typedef enum {
    STATE_INSTANTIATED = 1,
    STATE_INITIALIZATION = 2,
    STATE_STEP = 4,
    STATE_TERMINATED = 8,
    STATE_ERROR = 16,
    STATE_CONFIGURATION = 32,  /* FMI 3: structural parameters may be set */
    STATE_EVENT = 64           /* FMI 3 event mode: clocks tick, clocked variables are exchanged */
} ModelLifecycle;

typedef struct ModelInstance ModelInstance;
typedef void (*ModelLogger)(ModelInstance *m, int status, const char *category, const char *message);

struct ModelInstance {
    double r[N_REALS];     /* all variables, indexed by value reference (a String or Binary: its length) */
    /* String and Binary parameters' bytes (VAR_BYTES[vr] is the slot), NUL-terminated: fixed after
     * initialization, so not part of the FMU state */
    unsigned char bytes[N_BYTES_SLOTS][BYTES_CAP + 1];
    double time;           /* s, the current communication point */
    ModelState state;      /* model-private (planned trajectory, counters, ...) */
#ifdef MODEL_ECU
    EcuState ecu;          /* the ECU variant's counters and send time (not part of the FMU state) */
#endif
    /* glue bookkeeping below: not part of the FMU state copied by get/set FMU state */
    int lifecycle;
    int logging_on;
    int event_mode_used;   /* FMI 3: the importer handles events (eventModeUsed) */
    int early_return;      /* FMI 3: a step may end at an event inside it (earlyReturnAllowed) */
    char instance_name[128];
    ModelLogger logger;
    void *env;             /* glue-specific: callbacks of the importer */
};

/* Implemented by each model. */
void model_reset(ModelInstance *m);                 /* start values are already in r[]; reset ModelState */
ModelStatus model_initialize(ModelInstance *m);     /* on exit from initialization mode */
ModelStatus model_calculate(ModelInstance *m);      /* outputs from the inputs at m->time */
ModelStatus model_do_step(ModelInstance *m, double t, double h);  /* advance [t, t+h] */

#ifdef MODEL_EVENT_MODE
/* Implemented by an event-mode model (model.toml event_mode = true).  A Clock's slot r[vr] is 1.0
 * while it is active.  Times in s. */
double model_next_event(ModelInstance *m);          /* when its next own event is (an output clock's tick); INFINITY: none */
ModelStatus model_enter_event(ModelInstance *m);    /* event mode at m->time: tick the output clocks due, fill their variables */
ModelStatus model_update_discrete(ModelInstance *m);/* fmi3UpdateDiscreteStates: read the active input clocks' variables */
double model_countdown(ModelInstance *m, unsigned int vr);  /* a countdown clock: s to its next tick, < 0 not known */
/* A clocked Binary output's bytes, set by the model at a tick (n at most its max). */
ModelStatus model_set_bytes(ModelInstance *m, unsigned int vr, const void *data, size_t n);
#ifdef MODEL_FMI_HOOKS
/* A test model (its config.h defines MODEL_FMI_HOOKS) rewrites what the glue tells the importer,
 * to be wrong on purpose (tests/data/fmus/ls_bus_node's hostile modes): fmi3UpdateDiscreteStates'
 * next event time, each value fmi3GetBinary gives, fmi3DoStep's early return. */
void model_hook_next_event(ModelInstance *m, int *defined, double *next);
void model_hook_binary(ModelInstance *m, unsigned int vr, const unsigned char **value, size_t *size);
void model_hook_step(ModelInstance *m, int *early, double *last_time);
#endif
#endif

/* Provided by the glue (model_services.c, which calls no model function: no circle). */
/* A String or Binary parameter's bytes (NUL-terminated) and their number; NULL if vr is not one. */
const unsigned char *model_bytes(const ModelInstance *m, unsigned int vr, size_t *len);
void model_log(ModelInstance *m, int status, const char *category, const char *fmt, ...);
/* Whether every element of n parameters (value references vrs, names for the message; NJ elements
 * each when per_joint, else one) is finite; if one is not, says which, by name and element. */
int model_parameters_finite(ModelInstance *m, int per_joint, int n, const unsigned int vrs[], const char *const names[]);
#define model_error(m, ...) model_log((m), MODEL_ERROR, "logStatusError", __VA_ARGS__)

#endif
