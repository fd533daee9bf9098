/* ls_bus_node: the time of the next send, whether the Configuration went out, a send counter,
 * whether the countdown clock's next interval is yet to be said. */
#ifndef LS_BUS_NODE_CONFIG_H
#define LS_BUS_NODE_CONFIG_H
#define MODEL_FMI_HOOKS  /* its hostile modes rewrite what the glue says (fmus/common/model.h) */
typedef struct {
    double next_tx;    /* s */
    int configured;
    unsigned int counter;
    int announce;      /* the countdown clock's next interval is to be said (at the start, after a tick) */
} ModelState;
#endif
