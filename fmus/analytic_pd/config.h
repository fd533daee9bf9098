/* analytic_pd: per joint, the current plan and its bookkeeping. */
#ifndef ANALYTIC_PD_CONFIG_H
#define ANALYTIC_PD_CONFIG_H
#include "planner.h"

#define AP_MAX_JOINTS 16
typedef struct {
    Plan plan[AP_MAX_JOINTS];
    int has_plan[AP_MAX_JOINTS];
    int holding[AP_MAX_JOINTS]; /* the final target's time has passed: hold its position */
    double stale_td[AP_MAX_JOINTS]; /* s: the stale target time last warned about */
    double h;                   /* s: the last communication step size (0 before the first step) */
} ModelState;
#endif
