/* Internal state of the PID controller (plain data: copied and serialized as bytes). */
#ifndef MODEL_H
#define MODEL_H

typedef struct {
    double I; /* integral of the position error */
} ModelState;

#endif
