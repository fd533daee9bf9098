/* The ramp-setpoint plan's type (ramp.c has the mathematics): what the model's private state
 * holds, so config.h includes this, and only model.c the planner itself. */
#ifndef TB_RAMP_H
#define TB_RAMP_H

typedef struct {
    double t0, td;           /* s, absolute: plan start and target time */
    double theta0, omega0;   /* rad, rad/s at t0 */
    double theta_d, omega_d; /* rad, rad/s: the target */
    double lambda;           /* 1/s: gamma / (2 m) of the PD about the setpoint */
    double alpha0, jerk0;    /* rad/s^2, rad/s^3: the planned acceleration and jerk at t0 */
} RampPlan;

#endif
