/* FMI 3.0 co-simulation glue, written once and compiled with each model. */
#include "fmi3Functions.h"
#include "model_common.c"

typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Fmi3Env;

static void fmi3_logger(ModelInstance *m, int status, const char *category, const char *message) {
    Fmi3Env *e = (Fmi3Env *)m->env;
    if (e && e->log) e->log(e->env, (fmi3Status)status, category, message);
}

#define M ((ModelInstance *)instance)
#define UNSUPPORTED(call)                                                      \
    do {                                                                       \
        if (instance) model_error(M, "%s is not supported by this FMU", call); \
        return fmi3Error;                                                      \
    } while (0)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories, const fmi3String categories[]) {
    (void)nCategories; (void)categories;
    if (!instance) return fmi3Error;
    M->logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
                                          fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
                                         fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    ModelInstance *m;
    Fmi3Env *e;
    (void)resourcePath; (void)visible; (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
#ifndef MODEL_EVENT_MODE
    if (eventModeUsed) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "event mode is not supported by this FMU");
        return NULL;
    }
#endif
    if (!instantiationToken || strcmp(instantiationToken, MODEL_TOKEN) != 0) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "wrong instantiation token: this FMU was not built from the modelDescription.xml given");
        return NULL;
    }
    e = (Fmi3Env *)calloc(1, sizeof *e);
    if (!e) return NULL;
    e->env = instanceEnvironment;
    e->log = logMessage;
    m = instance_new(instanceName, instantiationToken, fmi3_logger, e, loggingOn);
    if (!m) {
        free(e);
        return NULL;
    }
    m->event_mode_used = eventModeUsed ? 1 : 0;
    m->early_return = earlyReturnAllowed ? 1 : 0;
    return m;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
                                               fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    free(M->env);
    free(M);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!allowed(M, "fmi3EnterInitializationMode", STATE_INSTANTIATED)) return fmi3Error;
    M->time = startTime;
    M->lifecycle = STATE_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ModelStatus s;
    if (!allowed(M, "fmi3ExitInitializationMode", STATE_INITIALIZATION)) return fmi3Error;
    s = exit_initialization(M);
#ifdef MODEL_EVENT_MODE
    /* FMI 3: with event mode, initialization ends in event mode (the clocks due at the start) */
    if (s <= MODEL_WARNING && M->event_mode_used) {
        ModelStatus e;
        M->lifecycle = STATE_EVENT;
        e = model_enter_event(M);
        if (e > s) s = e;
        if (s > MODEL_WARNING) M->lifecycle = STATE_ERROR;
    }
#endif
    return (fmi3Status)s;
}

#ifdef MODEL_EVENT_MODE
fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ModelStatus s;
    if (!allowed(M, "fmi3EnterEventMode", STATE_STEP)) return fmi3Error;
    if (!M->event_mode_used) {
        model_error(M, "fmi3EnterEventMode: this instance was instantiated without event mode (eventModeUsed)");
        return fmi3Error;
    }
    M->lifecycle = STATE_EVENT;
    s = model_enter_event(M);
    if (s > MODEL_WARNING) M->lifecycle = STATE_ERROR;
    return (fmi3Status)s;
}

/* Whether vr is a Clock (of the causality given, if one is: CAUSALITY_INPUT, CAUSALITY_OUTPUT). */
static int is_clock(ModelInstance *m, const char *call, fmi3ValueReference vr, int causality) {
    if (vr >= N_REALS || VAR_TYPE[vr] != TYPE_CLOCK || (causality >= 0 && VAR_CAUSALITY[vr] != causality)) {
        model_error(m, "%s: value reference %u is not a%s Clock", call, vr,
                    causality == CAUSALITY_INPUT ? "n input" : causality == CAUSALITY_OUTPUT ? "n output" : "");
        return 0;
    }
    return 1;
}
#else
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { UNSUPPORTED("fmi3EnterEventMode"); }
#endif

fmi3Status fmi3Terminate(fmi3Instance instance) {
    if (!allowed(M, "fmi3Terminate", STATE_STEP | STATE_EVENT | STATE_ERROR | STATE_INITIALIZATION)) return fmi3Error;
    M->lifecycle = STATE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    if (!instance) return fmi3Error;
    instance_reset(M);
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    if (!allowed(M, "fmi3GetFloat64", STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_EVENT | STATE_TERMINATED | STATE_ERROR))
        return fmi3Error;
    return (fmi3Status)get_reals(M, "fmi3GetFloat64", valueReferences, nValueReferences, values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    if (!allowed(M, "fmi3SetFloat64", STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_EVENT | STATE_CONFIGURATION))
        return fmi3Error;
    return (fmi3Status)set_reals(M, "fmi3SetFloat64", valueReferences, nValueReferences, values, nValues);
}

/* The other types (testbench.fmus TYPES): the variables of the model with that type, converted
 * from and to the doubles in r[].  An Enumeration is read and written as Int64 (FMI 3). */
#define GET_STATES (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_EVENT | STATE_TERMINATED | STATE_ERROR | STATE_CONFIGURATION)
#define SET_STATES (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_EVENT | STATE_CONFIGURATION)
#define AS_BOOLEAN(x) ((x) != 0.0)
#define FROM_BOOLEAN(v) ((v) ? 1.0 : 0.0)
#define TYPED(T, ctype, mask, GET, SET)                                                                   \
    static ModelStatus get_##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,         \
                               ctype values[], size_t nvalues) { TYPED_GET_BODY("fmi3Get" #T, mask, GET) } \
    static ModelStatus set_##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,         \
                               const ctype values[], size_t nvalues) { TYPED_SET_BODY("fmi3Set" #T, mask, SET) } \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],             \
                          size_t nValueReferences, ctype values[], size_t nValues) {                     \
        if (!allowed(M, "fmi3Get" #T, GET_STATES)) return fmi3Error;                                     \
        return (fmi3Status)get_##T(instance, valueReferences, nValueReferences, values, nValues);        \
    }                                                                                                    \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],             \
                          size_t nValueReferences, const ctype values[], size_t nValues) {               \
        if (!allowed(M, "fmi3Set" #T, SET_STATES)) return fmi3Error;                                     \
        return (fmi3Status)set_##T(instance, valueReferences, nValueReferences, values, nValues);        \
    }
TYPED(Float32, fmi3Float32, TYPE_BIT(TYPE_FLOAT32), (fmi3Float32), (double))
TYPED(Int8, fmi3Int8, TYPE_BIT(TYPE_INT8), (fmi3Int8), (double))
TYPED(UInt8, fmi3UInt8, TYPE_BIT(TYPE_UINT8), (fmi3UInt8), (double))
TYPED(Int16, fmi3Int16, TYPE_BIT(TYPE_INT16), (fmi3Int16), (double))
TYPED(UInt16, fmi3UInt16, TYPE_BIT(TYPE_UINT16), (fmi3UInt16), (double))
TYPED(Int32, fmi3Int32, TYPE_BIT(TYPE_INT32), (fmi3Int32), (double))
TYPED(UInt32, fmi3UInt32, TYPE_BIT(TYPE_UINT32), (fmi3UInt32), (double))
TYPED(Int64, fmi3Int64, TYPE_BIT(TYPE_INT64) | TYPE_BIT(TYPE_ENUMERATION), (fmi3Int64), (double))
TYPED(UInt64, fmi3UInt64, TYPE_BIT(TYPE_UINT64), (fmi3UInt64), (double))
TYPED(Boolean, fmi3Boolean, TYPE_BIT(TYPE_BOOLEAN), AS_BOOLEAN, FROM_BOOLEAN)

/* String and Binary parameters (model_common.c keeps their bytes). */
fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         fmi3String values[], size_t nValues) {
    size_t i;
    if (!allowed(M, "fmi3GetString", GET_STATES)) return fmi3Error;
    if (!check_bytes(M, "fmi3GetString", valueReferences, nValueReferences, TYPE_STRING, nValues)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) values[i] = (fmi3String)model_bytes(M, valueReferences[i], NULL);
    return fmi3OK;
}
fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const fmi3String values[], size_t nValues) {
    size_t i;
    if (!allowed(M, "fmi3SetString", SET_STATES)) return fmi3Error;
    if (!check_bytes(M, "fmi3SetString", valueReferences, nValueReferences, TYPE_STRING, nValues)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        const char *v = values[i] ? values[i] : "";
        if (set_bytes(M, "fmi3SetString", valueReferences[i], v, strlen(v)) != MODEL_OK) return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    size_t i;
    if (!allowed(M, "fmi3GetBinary", GET_STATES)) return fmi3Error;
    if (!check_bytes(M, "fmi3GetBinary", valueReferences, nValueReferences, TYPE_BINARY, nValues)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        values[i] = model_bytes(M, valueReferences[i], &valueSizes[i]);
#if defined(MODEL_EVENT_MODE) && defined(MODEL_FMI_HOOKS)
        model_hook_binary(M, valueReferences[i], &values[i], &valueSizes[i]);
#endif
    }
    return fmi3OK;
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    size_t i;
    if (!allowed(M, "fmi3SetBinary", SET_STATES)) return fmi3Error;
    if (!check_bytes(M, "fmi3SetBinary", valueReferences, nValueReferences, TYPE_BINARY, nValues)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++)
        if (set_bytes(M, "fmi3SetBinary", valueReferences[i], values[i], values[i] ? valueSizes[i] : 0) != MODEL_OK)
            return fmi3Error;
    return fmi3OK;
}
#ifdef MODEL_EVENT_MODE
/* Clocks, in event mode: an output clock reads active once per tick (FMI 3), an input clock is
 * what the importer set until fmi3UpdateDiscreteStates. */
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]) {
    size_t i;
    if (!allowed(M, "fmi3GetClock", STATE_EVENT)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        fmi3ValueReference k = valueReferences[i];
        if (!is_clock(M, "fmi3GetClock", k, -1)) return fmi3Error;
        values[i] = M->r[k] != 0.0 ? fmi3ClockActive : fmi3ClockInactive;
        if (VAR_CAUSALITY[k] == CAUSALITY_OUTPUT) M->r[k] = 0.0;
    }
    return fmi3OK;
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]) {
    size_t i;
    if (!allowed(M, "fmi3SetClock", STATE_EVENT)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        if (!is_clock(M, "fmi3SetClock", valueReferences[i], CAUSALITY_INPUT)) return fmi3Error;
        M->r[valueReferences[i]] = values[i] ? 1.0 : 0.0;
    }
    return fmi3OK;
}
#else
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values; UNSUPPORTED("fmi3GetClock");
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values; UNSUPPORTED("fmi3SetClock");
}
#endif

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, size_t *nDependencies) {
    (void)valueReference; (void)nDependencies; UNSUPPORTED("fmi3GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies; UNSUPPORTED("fmi3GetVariableDependencies");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) { return (fmi3Status)state_get(M, FMUState); }
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) { return (fmi3Status)state_set(M, FMUState); }
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) { (void)instance; state_free(FMUState); return fmi3OK; }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)instance; (void)FMUState; return (fmi3Status)state_size(size);
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) {
    return state_serialize(instance ? M : NULL, FMUState, (unsigned char *)serializedState, size,
                           "fmi3SerializeFMUState") == MODEL_OK ? fmi3OK : fmi3Error;
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size, fmi3FMUState *FMUState) {
    /* FMI 3: always a new state */
    return state_deserialize(instance ? M : NULL, (const unsigned char *)serializedState, size, FMUState, 0,
                             "fmi3DeserializeFMUState") == MODEL_OK ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    UNSUPPORTED("fmi3GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    UNSUPPORTED("fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    if (!allowed(M, "fmi3EnterConfigurationMode", STATE_INSTANTIATED)) return fmi3Error;
    M->lifecycle = STATE_CONFIGURATION;
    return fmi3OK;
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    if (!allowed(M, "fmi3ExitConfigurationMode", STATE_CONFIGURATION)) return fmi3Error;
    M->lifecycle = STATE_INSTANTIATED;
    return fmi3OK;
}
#ifdef MODEL_EVENT_MODE
/* A constant clock's interval is its period; a countdown clock's, the model's (when known). */
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    size_t i;
    if (!allowed(M, "fmi3GetIntervalDecimal", STATE_INITIALIZATION | STATE_STEP | STATE_EVENT)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        fmi3ValueReference k = valueReferences[i];
        if (!is_clock(M, "fmi3GetIntervalDecimal", k, CAUSALITY_INPUT)) return fmi3Error;
        if (VAR_INTERVAL[k] == INTERVAL_CONSTANT) {
            intervals[i] = VAR_PERIOD[k];
            qualifiers[i] = fmi3IntervalUnchanged;
        } else if (VAR_INTERVAL[k] == INTERVAL_COUNTDOWN) {
            double d = model_countdown(M, k);
            intervals[i] = d < 0 ? 0.0 : d;
            qualifiers[i] = d < 0 ? fmi3IntervalNotYetKnown : fmi3IntervalChanged;
        } else {
            model_error(M, "fmi3GetIntervalDecimal: value reference %u is a triggered Clock: it has no interval", k);
            return fmi3Error;
        }
    }
    return fmi3OK;
}
#else
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers; UNSUPPORTED("fmi3GetIntervalDecimal");
}
#endif
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers; UNSUPPORTED("fmi3GetIntervalFraction");
}
#ifdef MODEL_EVENT_MODE
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]) {
    size_t i;
    if (!allowed(M, "fmi3GetShiftDecimal", STATE_INITIALIZATION | STATE_STEP | STATE_EVENT)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        if (!is_clock(M, "fmi3GetShiftDecimal", valueReferences[i], CAUSALITY_INPUT)) return fmi3Error;
        shifts[i] = VAR_SHIFT[valueReferences[i]];
    }
    return fmi3OK;
}
#else
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts; UNSUPPORTED("fmi3GetShiftDecimal");
}
#endif
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; UNSUPPORTED("fmi3GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                                  const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; UNSUPPORTED("fmi3SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; UNSUPPORTED("fmi3SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                               const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts; UNSUPPORTED("fmi3SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; UNSUPPORTED("fmi3SetShiftFraction");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { UNSUPPORTED("fmi3EvaluateDiscreteStates"); }
#ifdef MODEL_EVENT_MODE
/* The model reads its active input clocks' variables; then every clock is inactive (FMI 3). */
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate, fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged, fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    ModelStatus s;
    unsigned int k;
    int defined;
    double next;
    if (!allowed(M, "fmi3UpdateDiscreteStates", STATE_EVENT)) return fmi3Error;
    s = model_update_discrete(M);
    if (s > MODEL_WARNING) {
        M->lifecycle = STATE_ERROR;
        return (fmi3Status)s;
    }
    for (k = 0; k < N_REALS; k++)
        if (VAR_TYPE[k] == TYPE_CLOCK) M->r[k] = 0.0;
    next = model_next_event(M);
    defined = isfinite(next);
    if (!defined) next = 0.0;
#ifdef MODEL_FMI_HOOKS
    model_hook_next_event(M, &defined, &next);
#endif
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = defined ? fmi3True : fmi3False;
    if (nextEventTime) *nextEventTime = next;
    return (fmi3Status)s;
}
#else
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate, fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged, fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    UNSUPPORTED("fmi3UpdateDiscreteStates");
}
#endif

/* Model exchange: not offered. */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { UNSUPPORTED("fmi3EnterContinuousTimeMode"); }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    UNSUPPORTED("fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { (void)time; UNSUPPORTED("fmi3SetTime"); }
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates; UNSUPPORTED("fmi3SetContinuousStates");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates; UNSUPPORTED("fmi3GetContinuousStateDerivatives");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators; UNSUPPORTED("fmi3GetEventIndicators");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates; UNSUPPORTED("fmi3GetContinuousStates");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates; UNSUPPORTED("fmi3GetNominalsOfContinuousStates");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (!instance) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (!instance) return fmi3Error;
    *nContinuousStates = 0;
    return fmi3OK;
}

/* Co-simulation. */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    if (!allowed(M, "fmi3EnterStepMode", STATE_STEP | STATE_EVENT)) return fmi3Error;
    M->lifecycle = STATE_STEP;
    return fmi3OK;
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    UNSUPPORTED("fmi3GetOutputDerivatives");
}
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    fmi3Status s;
    int event = 0, early = 0;
    double last;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(M, "fmi3DoStep", STATE_STEP)) return fmi3Error;
#ifdef MODEL_EVENT_MODE
    if (M->event_mode_used) {
        /* the model's next event within the step: the step ends there if it may (early return),
         * else at its end, late; either way the importer is told to handle it */
        double end = currentCommunicationPoint + communicationStepSize, next = model_next_event(M);
        double eps = 1e-12 * (1.0 + fabs(end));
        if (next <= end + eps) {
            event = 1;
            if (M->early_return && next < end - eps && next > currentCommunicationPoint + eps) {
                communicationStepSize = next - currentCommunicationPoint;
                early = 1;
            }
        }
    }
#endif
    s = (fmi3Status)do_step(M, currentCommunicationPoint, communicationStepSize);
    last = M->time;
#if defined(MODEL_EVENT_MODE) && defined(MODEL_FMI_HOOKS)
    model_hook_step(M, &early, &last);
#endif
    if (eventHandlingNeeded) *eventHandlingNeeded = event ? fmi3True : fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = early ? fmi3True : fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = last;
    return s;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime; UNSUPPORTED("fmi3ActivateModelPartition");
}
