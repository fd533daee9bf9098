/* hermite_pd: the spline's two knots. */
#ifndef HERMITE_PD_CONFIG_H
#define HERMITE_PD_CONFIG_H
#define HP_MAX_JOINTS 16
typedef struct {
    int started;                 /* the first knot (initial state) is set */
    double t0, t1;               /* s: knot times */
    double q0[HP_MAX_JOINTS], v0[HP_MAX_JOINTS];
    double q1[HP_MAX_JOINTS], v1[HP_MAX_JOINTS];
    double stale_td;             /* s: the stale target time last warned about */
} ModelState;
#endif
