/* pd: model-private state.  The PD law is memoryless, so there is none. */
#ifndef PD_CONFIG_H
#define PD_CONFIG_H
typedef struct {
    int unused;
} ModelState;
#endif
