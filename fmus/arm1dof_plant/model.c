/* arm1dof_plant: the rod of seed 000 about its joint,
 *   I a = tau - m g (L/2) cos q,   I = m L^2 / 3 + armature,
 * advanced over [t, t+h] by semi-implicit Euler (v' = v + h a, q' = q + h v'), the integrator of
 * the Pinocchio plant (testbench/components/plant.py), so that the two plants agree. */
#include <math.h>
#include "model.h"

void model_reset(ModelInstance *m) { m->state.inertia = 0.0; }

ModelStatus model_initialize(ModelInstance *m) {
    static const unsigned int FINITE[] = {VR_mass, VR_length, VR_gravity, VR_armature};
    static const char *const NAMES[] = {"mass", "length", "gravity", "armature"};
    double mass = m->r[VR_mass], length = m->r[VR_length];
    double g = m->r[VR_gravity], armature = m->r[VR_armature];
    if (!model_parameters_finite(m, 0, 4, FINITE, NAMES)) return MODEL_ERROR;
    if (!(mass > 0) || !(length > 0) || !(g >= 0) || !(armature >= 0)) {
        model_error(m, "mass and length must be finite and > 0, gravity and armature finite and >= 0");
        return MODEL_ERROR;
    }
    m->state.inertia = mass * length * length / 3.0 + armature;
    if (!(isfinite(m->state.inertia) && m->state.inertia > 0)) {
        model_error(m, "mass %g and length %g give an inertia of %g kg m^2", mass, length, m->state.inertia);
        return MODEL_ERROR;
    }
    m->r[VR_q] = m->r[VR_q0];
    m->r[VR_v] = m->r[VR_v0];
    m->r[VR_tau_applied] = 0.0;
    m->r[VR_m] = m->state.inertia;
    return MODEL_OK;
}

ModelStatus model_calculate(ModelInstance *m) { (void)m; return MODEL_OK; /* outputs are states */ }

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    double tau = m->r[VR_tau];
    double gravity_torque = -m->r[VR_mass] * m->r[VR_gravity] * 0.5 * m->r[VR_length] * cos(m->r[VR_q]);
    double a = (tau + gravity_torque) / m->state.inertia; /* rad/s^2 */
    (void)t;
    m->r[VR_v] += h * a;
    m->r[VR_q] += h * m->r[VR_v];
    m->r[VR_tau_applied] = tau;
    return MODEL_OK;
}
