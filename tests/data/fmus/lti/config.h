/* lti: no private state (x is a local variable in r[]). */
#ifndef LTI_CONFIG_H
#define LTI_CONFIG_H
typedef struct {
    int unused;
} ModelState;
#endif
