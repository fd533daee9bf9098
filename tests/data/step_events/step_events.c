/* The Reference-FMUs' FMI glue (tests/data/reference_fmus/src) with step events: compiled in its
 * stead, it includes the glue with its fmiXCompletedIntegratorStep renamed, and exports one that
 * calls it, then asks the importer for event mode (enterEventMode) once the FMU's time has passed
 * the next multiple of STEP_EVENT_EVERY seconds: a step event, as a model that switches its state
 * selection does.  The testbench's test data; the model is any of the glue's (me_arm1dof here). */
#include "config.h"

#define STEP_EVENT_EVERY 0.25

#if FMI_VERSION == 2
#include "fmi2Functions.h"
#undef fmi2CompletedIntegratorStep
#define fmi2CompletedIntegratorStep glue_completed_integrator_step
#include "fmi2Functions.c"
#undef fmi2CompletedIntegratorStep

static double next_step_event = STEP_EVENT_EVERY;  /* (one instance a process in the tests) */

fmi2Status glue_completed_integrator_step(fmi2Component, fmi2Boolean, fmi2Boolean *, fmi2Boolean *);

FMI2_Export fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    fmi2Status status = glue_completed_integrator_step(c, noSetFMUStatePriorToCurrentPoint, enterEventMode,
                                                       terminateSimulation);
    ModelInstance *comp = (ModelInstance *)c;
    if (status <= fmi2Warning && comp->time >= next_step_event) {
        *enterEventMode = fmi2True;
        while (next_step_event <= comp->time) next_step_event += STEP_EVENT_EVERY;
    }
    return status;
}
#else
#include "fmi3Functions.h"
#undef fmi3CompletedIntegratorStep
#define fmi3CompletedIntegratorStep glue_completed_integrator_step
#include "fmi3Functions.c"
#undef fmi3CompletedIntegratorStep

static double next_step_event = STEP_EVENT_EVERY;

fmi3Status glue_completed_integrator_step(fmi3Instance, fmi3Boolean, fmi3Boolean *, fmi3Boolean *);

FMI3_Export fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    fmi3Status status = glue_completed_integrator_step(instance, noSetFMUStatePriorToCurrentPoint, enterEventMode,
                                                       terminateSimulation);
    ModelInstance *comp = (ModelInstance *)instance;
    if (status <= fmi3Warning && comp->time >= next_step_event) {
        *enterEventMode = fmi3True;
        while (next_step_event <= comp->time) next_step_event += STEP_EVENT_EVERY;
    }
    return status;
}
#endif
