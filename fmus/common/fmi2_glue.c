/* FMI 2.0 co-simulation glue, written once and compiled with each model. */
#include "fmi2Functions.h"
#include "model_common.c"

typedef struct {
    fmi2CallbackFunctions cb;
} Fmi2Env;

static void fmi2_logger(ModelInstance *m, int status, const char *category, const char *message) {
    /* The message goes in the format position with '%' doubled: importers whose logger
     * takes no varargs (ctypes callbacks) then still print it verbatim. */
    Fmi2Env *e = (Fmi2Env *)m->env;
    char escaped[2048];
    size_t i, j = 0;
    if (!e || !e->cb.logger) return;
    for (i = 0; message[i] && j + 2 < sizeof escaped; i++) {
        if (message[i] == '%') escaped[j++] = '%';
        escaped[j++] = message[i];
    }
    escaped[j] = '\0';
    e->cb.logger(e->cb.componentEnvironment, m->instance_name, (fmi2Status)status, category, escaped);
}

#define M ((ModelInstance *)c)
#define UNSUPPORTED(call)                                                  \
    do {                                                                   \
        if (c) model_error(M, "%s is not supported by this FMU", call);    \
        return fmi2Error;                                                  \
    } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[]) {
    (void)nCategories; (void)categories;
    if (!c) return fmi2Error;
    M->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ModelInstance *m;
    Fmi2Env *e;
    (void)fmuResourceLocation; (void)visible;
    if (!functions || !functions->logger) return NULL;
    if (fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                          "this FMU supports co-simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_TOKEN) != 0) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                          "wrong GUID: this FMU was not built from the modelDescription.xml given");
        return NULL;
    }
    e = (Fmi2Env *)calloc(1, sizeof *e);
    if (!e) return NULL;
    e->cb = *functions;
    m = instance_new(instanceName, fmuGUID, fmi2_logger, e, loggingOn);
    if (!m) free(e);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    free(M->env);
    free(M);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!allowed(M, "fmi2SetupExperiment", STATE_INSTANTIATED)) return fmi2Error;
    M->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    if (!allowed(M, "fmi2EnterInitializationMode", STATE_INSTANTIATED)) return fmi2Error;
    M->lifecycle = STATE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    if (!allowed(M, "fmi2ExitInitializationMode", STATE_INITIALIZATION)) return fmi2Error;
    return (fmi2Status)exit_initialization(M);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    if (!allowed(M, "fmi2Terminate", STATE_STEP | STATE_ERROR | STATE_INITIALIZATION)) return fmi2Error;
    M->lifecycle = STATE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    if (!c) return fmi2Error;
    instance_reset(M);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    if (!allowed(M, "fmi2GetReal", STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_TERMINATED | STATE_ERROR))
        return fmi2Error;
    return (fmi2Status)get_reals(M, "fmi2GetReal", vr, nvr, value, nvr);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    if (!allowed(M, "fmi2SetReal", STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP)) return fmi2Error;
    return (fmi2Status)set_reals(M, "fmi2SetReal", vr, nvr, value, nvr);
}

/* Integer (Int32 and Enumeration variables) and Boolean: converted from and to the doubles in r[]. */
#define GET_STATES (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_TERMINATED | STATE_ERROR)
#define SET_STATES (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP)
#define AS_BOOLEAN(x) ((x) != 0.0 ? fmi2True : fmi2False)
#define FROM_BOOLEAN(v) ((v) ? 1.0 : 0.0)
static ModelStatus get_integers_n(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, size_t nvalues, fmi2Integer values[]) {
    TYPED_GET_BODY("fmi2GetInteger", TYPE_BIT(TYPE_INT32) | TYPE_BIT(TYPE_ENUMERATION), (fmi2Integer))
}
static ModelStatus set_integers_n(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, size_t nvalues, const fmi2Integer values[]) {
    TYPED_SET_BODY("fmi2SetInteger", TYPE_BIT(TYPE_INT32) | TYPE_BIT(TYPE_ENUMERATION), (double))
}
static ModelStatus get_booleans_n(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, size_t nvalues, fmi2Boolean values[]) {
    TYPED_GET_BODY("fmi2GetBoolean", TYPE_BIT(TYPE_BOOLEAN), AS_BOOLEAN)
}
static ModelStatus set_booleans_n(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, size_t nvalues, const fmi2Boolean values[]) {
    TYPED_SET_BODY("fmi2SetBoolean", TYPE_BIT(TYPE_BOOLEAN), FROM_BOOLEAN)
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    if (!allowed(M, "fmi2GetInteger", GET_STATES)) return fmi2Error;
    return (fmi2Status)get_integers_n(c, vr, nvr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    if (!allowed(M, "fmi2GetBoolean", GET_STATES)) return fmi2Error;
    return (fmi2Status)get_booleans_n(c, vr, nvr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    size_t i;
    if (!allowed(M, "fmi2GetString", STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_TERMINATED | STATE_ERROR))
        return fmi2Error;
    if (!check_bytes(M, "fmi2GetString", vr, nvr, TYPE_STRING, nvr)) return fmi2Error;
    for (i = 0; i < nvr; i++) value[i] = (fmi2String)model_bytes(M, vr[i], NULL);
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    if (!allowed(M, "fmi2SetInteger", SET_STATES)) return fmi2Error;
    return (fmi2Status)set_integers_n(c, vr, nvr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    if (!allowed(M, "fmi2SetBoolean", SET_STATES)) return fmi2Error;
    return (fmi2Status)set_booleans_n(c, vr, nvr, nvr, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    size_t i;
    if (!allowed(M, "fmi2SetString", STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP)) return fmi2Error;
    if (!check_bytes(M, "fmi2SetString", vr, nvr, TYPE_STRING, nvr)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const char *v = value[i] ? value[i] : "";
        if (set_bytes(M, "fmi2SetString", vr[i], v, strlen(v)) != MODEL_OK) return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) { return (fmi2Status)state_get(M, FMUstate); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) { return (fmi2Status)state_set(M, FMUstate); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) { (void)c; state_free(FMUstate); return fmi2OK; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)c; (void)FMUstate; return (fmi2Status)state_size(size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    return state_serialize(c ? M : NULL, FMUstate, (unsigned char *)serializedState, size, "fmi2SerializeFMUstate")
        == MODEL_OK ? fmi2OK : fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUstate) {
    /* FMI 2: a state given in *FMUstate is overwritten */
    return state_deserialize(c ? M : NULL, (const unsigned char *)serializedState, size, FMUstate, 1,
                             "fmi2DeSerializeFMUstate") == MODEL_OK ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    UNSUPPORTED("fmi2GetDirectionalDerivative");
}

/* Model exchange: declared by the headers, not offered by this FMU. */
fmi2Status fmi2EnterEventMode(fmi2Component c) { UNSUPPORTED("fmi2EnterEventMode"); }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) { (void)eventInfo; UNSUPPORTED("fmi2NewDiscreteStates"); }
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { UNSUPPORTED("fmi2EnterContinuousTimeMode"); }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    UNSUPPORTED("fmi2CompletedIntegratorStep");
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { (void)time; UNSUPPORTED("fmi2SetTime"); }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) { (void)x; (void)nx; UNSUPPORTED("fmi2SetContinuousStates"); }
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) { (void)derivatives; (void)nx; UNSUPPORTED("fmi2GetDerivatives"); }
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) { (void)eventIndicators; (void)ni; UNSUPPORTED("fmi2GetEventIndicators"); }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { (void)x; (void)nx; UNSUPPORTED("fmi2GetContinuousStates"); }
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) { (void)x_nominal; (void)nx; UNSUPPORTED("fmi2GetNominalsOfContinuousStates"); }

/* Co-simulation. */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    UNSUPPORTED("fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    UNSUPPORTED("fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(M, "fmi2DoStep", STATE_STEP)) return fmi2Error;
    return (fmi2Status)do_step(M, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) { UNSUPPORTED("fmi2CancelStep"); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) { (void)s; (void)value; UNSUPPORTED("fmi2GetStatus"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (c && s == fmi2LastSuccessfulTime) { *value = M->time; return fmi2OK; }
    UNSUPPORTED("fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) { (void)s; (void)value; UNSUPPORTED("fmi2GetIntegerStatus"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (c && s == fmi2Terminated) { *value = fmi2False; return fmi2OK; }
    UNSUPPORTED("fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) { (void)s; (void)value; UNSUPPORTED("fmi2GetStringStatus"); }
