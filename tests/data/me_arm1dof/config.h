/* me_arm1dof: seed 000's 1-DOF rod as a Model Exchange plant, written for the testbench's tests
 * against the Modelica Reference-FMUs' glue (tests/data/reference_fmus/src), which it is built
 * with (tests/conftest.py build_reference_fmu). */
#ifndef config_h
#define config_h

#define MODEL_IDENTIFIER me_arm1dof
#define INSTANTIATION_TOKEN "{6F1B3C2E-8A41-4D57-9C0E-3B2A1D7E5F10}"

#define CO_SIMULATION
#define MODEL_EXCHANGE

#define MAX_CONTINUOUS_STATES 2

#define SET_FLOAT64

#define FIXED_SOLVER_STEP 1e-3
#define DEFAULT_STOP_TIME 3

typedef enum {
    vr_time, vr_q, vr_der_q, vr_v, vr_der_v, vr_tau, vr_m, vr_mass, vr_length, vr_gravity, vr_tau_applied
} ValueReference;

typedef struct {
    double q, v, der_q, der_v;
    double tau, m, mass, length, gravity, tau_applied;
} ModelData;

#endif /* config_h */
