/* analytic_pd_ramp: per joint, the current plan and its bookkeeping. */
#ifndef ANALYTIC_PD_RAMP_CONFIG_H
#define ANALYTIC_PD_RAMP_CONFIG_H
#include "ramp.h"

#define AR_MAX_JOINTS 16
typedef struct {
    RampPlan plan[AR_MAX_JOINTS];
    int has_plan[AR_MAX_JOINTS];
    int holding[AR_MAX_JOINTS];     /* the target's time has passed: hold its position at rest */
    double stale_td[AR_MAX_JOINTS]; /* s: the stale target time last warned about */
    double h;                       /* s: the last communication step size (0 before the first step) */
    double t_in;                    /* s: the time of the inputs of the last step (its start) */
} ModelState;
#endif
