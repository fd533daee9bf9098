/* lti: der(x) = A x + B u, y = C x + D u, the matrices row-major at their current sizes (m, n, r
 * structural parameters, at most MAX_m, MAX_n, MAX_r); explicit Euler over each step. */
#include "model.h"

void model_reset(ModelInstance *m) { m->state.unused = 0; }

static int size_of(ModelInstance *m, int vr) { return (int)m->r[vr]; }

ModelStatus model_initialize(ModelInstance *m) {
    int i, n = size_of(m, VR_n);
    for (i = 0; i < n; i++) m->r[VR_x + i] = m->r[VR_x0 + i];
    return model_calculate(m);
}

ModelStatus model_calculate(ModelInstance *m) {
    int i, j, nu = size_of(m, VR_m), n = size_of(m, VR_n), ny = size_of(m, VR_r);
    for (i = 0; i < ny; i++) {
        double y = 0.0;
        for (j = 0; j < n; j++) y += m->r[VR_C + i * n + j] * m->r[VR_x + j];
        for (j = 0; j < nu; j++) y += m->r[VR_D + i * nu + j] * m->r[VR_u + j];
        m->r[VR_y + i] = y;
    }
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    int i, j, nu = size_of(m, VR_m), n = size_of(m, VR_n);
    double dx[MAX_n];
    (void)t;
    for (i = 0; i < n; i++) {
        double d = 0.0;
        for (j = 0; j < n; j++) d += m->r[VR_A + i * n + j] * m->r[VR_x + j];
        for (j = 0; j < nu; j++) d += m->r[VR_B + i * nu + j] * m->r[VR_u + j];
        dx[i] = d;
    }
    for (i = 0; i < n; i++) m->r[VR_x + i] += h * dx[i];
    return model_calculate(m);
}
