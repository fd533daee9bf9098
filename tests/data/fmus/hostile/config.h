/* hostile: no private state beyond a counter that keeps the stack overflow from being optimised away. */
#ifndef HOSTILE_CONFIG_H
#define HOSTILE_CONFIG_H
typedef struct {
    int depth;
} ModelState;
#endif
