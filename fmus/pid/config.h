/* pid: the integral of the position error per joint. */
#ifndef PID_CONFIG_H
#define PID_CONFIG_H
#define PID_MAX_JOINTS 16
typedef struct {
    double integral[PID_MAX_JOINTS]; /* rad s: int_0^t (q - q_target) */
} ModelState;
#endif
