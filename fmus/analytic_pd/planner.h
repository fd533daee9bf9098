/* The planner's types (planner.c has the mathematics): what the model's private state holds,
 * so config.h includes this, and only model.c the planner itself. */
#ifndef TB_PLANNER_H
#define TB_PLANNER_H

typedef struct {
    double growth_bound;  /* >= 1: largest e^{-u} allowed (negative damping) */
    double lambda_max;    /* 1/s: largest lambda = gamma / (2 m) allowed */
    double lambda_rest;   /* 1/s: lambda of a plan when every u fits (already at the target, at rest) */
} PlanLimits;

typedef struct {
    double t0, td;              /* s, absolute: plan start and target time */
    double theta0, omega0;      /* rad, rad/s at t0 */
    double theta_d, omega_d;    /* rad, rad/s: target */
    double u;                   /* lambda T */
    double lambda;              /* 1/s */
    double kappa;               /* rad/s^2: lambda^2 f */
    double f;                   /* rad: the f-adjustment (setpoint theta_d - f) */
    double rs;                  /* rad: R(u) S(u), for the trajectory */
    double omega_end;           /* rad/s: omega(td) of the plan */
    double gamma_eq3_per_m;     /* 1/s: gamma / m from eq. (3) through Lambert W (NaN if no real W) */
    int branch;                 /* 0 or -1: the Lambert W branch of eq. (3) */
    int reachable;              /* 1: omega(td) = omega_d */
    int iterations;             /* Newton-Raphson iterations */
} Plan;

#endif
