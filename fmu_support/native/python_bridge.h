/*
 * python_bridge.h: the Python side of the export library, under any FMI version's ABI layer.
 *
 * A Slave is one Python slave object in the interpreter of the host's process: an instance of
 * the class that a module defines deriving from a base class such as pythonfmu.Fmi2Slave
 * (PythonFMU's protocol: methods called by name, a log queue, FMU state as Python objects).
 * Which FMI call becomes which method is the ABI layer's business; this interface knows no FMI
 * type: value references are uint32_t, values are C doubles, int32_t, ints used as booleans
 * and UTF-8 strings, and messages go into the caller's LogQueue.
 *
 * Every function takes the GIL once and releases it once (an exception the calling thread
 * already had is saved and restored), moves the slave's log queue into the LogQueue after
 * the call, and turns every Python exception into one LOG_ERROR message (type, message and
 * the traceback's last lines) with no exception left set. Functions returning int give 1 on
 * success and 0 after queueing why. The interpreter is initialized by the first slave_open if
 * the process has none, and never finalized.
 */
#ifndef CABLE_COSIM_PYTHON_BRIDGE_H
#define CABLE_COSIM_PYTHON_BRIDGE_H

#include <stddef.h>
#include <stdint.h>

#include "log_queue.h"

typedef struct Slave Slave;
typedef struct SlaveState SlaveState; /* a saved FMU state: the object the slave's state method returned */

typedef struct {
    const char *instance_name; /* starts every message; passed as instance_name= */
    const char *resources;     /* the folder put first on sys.path (once) and passed as resources= */
    const char *module;        /* the module to import */
    const char *base_package;  /* the slave class derives from a class base_class of base_package or */
    const char *base_class;    /* of one of its modules; the most derived one is taken */
    int visible;               /* passed as visible= */
} SlaveSpec;

/* A method of the slave, by name; the bridge keeps its Python name in handle on first use. */
typedef struct {
    const char *name;
    void *handle;
} SlaveMethod;

#define SLAVE_METHOD(name) {name, NULL}

typedef enum {
    VALUE_FLOAT64, /* double */
    VALUE_INT32,   /* int32_t */
    VALUE_INT_BOOLEAN, /* int, 0 or 1 */
    VALUE_STRING,  /* const char *: UTF-8, NUL-terminated */
} ValueType;

/* Import the module and create the slave object; NULL after queueing why. */
Slave *slave_open(const SlaveSpec *spec, LogQueue *log);

/* Release the slave object and its class; after queueing the slave's last messages. */
void slave_close(Slave *s, LogQueue *log);

/* Replace the slave object by a new one of the same class (the module is not imported again).
 * On failure the slave has no object: every later call fails until a renew succeeds. */
int slave_renew(Slave *s, LogQueue *log);

/* Call method(args[0], ..., args[nargs - 1]), each a float, or None where given[i] is 0 (given
 * NULL: all given). With truth not NULL, *truth is the truth value of the result. */
int slave_call(Slave *s, SlaveMethod *method, size_t nargs, const double args[], const int given[], int *truth,
               LogQueue *log);

/* slave_call, then for each i < nfields: present[i] is whether the result has the attribute fields[i] (not None),
 * and values[i] its value as a float (a bool as 0 or 1), e.g. the fields of a step result. */
int slave_call_fields(Slave *s, SlaveMethod *method, size_t nargs, const double args[], const int given[], int *truth,
                      size_t nfields, SlaveMethod fields[], double values[], int present[], LogQueue *log);

/* values[0..nvalues) = method(vrs) for a sequence of exactly nvalues items, vrs the tuple of vr[0..nvr).
 * While a slave's get calls (or its set calls) repeat the same value references, vrs is the very
 * same tuple object. Strings stay valid until the slave's next VALUE_STRING get. nvr = nvalues = 0
 * calls no Python. */
int slave_get(Slave *s, SlaveMethod *method, ValueType type, const uint32_t vr[], size_t nvr, void *values,
              size_t nvalues, LogQueue *log);

/* method(vrs, [values[0], ..., values[nvalues - 1]]). */
int slave_set(Slave *s, SlaveMethod *method, ValueType type, const uint32_t vr[], size_t nvr, const void *values,
              size_t nvalues, LogQueue *log);

/* A state from method() (no arguments), stored into reuse when it is not NULL; NULL after queueing why
 * (reuse unchanged). */
SlaveState *slave_state_save(Slave *s, SlaveMethod *method, SlaveState *reuse, LogQueue *log);

/* method(state). */
int slave_state_restore(Slave *s, SlaveMethod *method, const SlaveState *state, LogQueue *log);

/* The bytes of bytes(method(state)), computed once per state and kept with it: *data stays valid
 * until the state is freed or stored into again. */
int slave_state_bytes(Slave *s, SlaveMethod *method, SlaveState *state, const unsigned char **data, size_t *size,
                      LogQueue *log);

/* A state from method(bytes(data[0..size))), stored into reuse when it is not NULL; NULL after
 * queueing why (reuse unchanged). */
SlaveState *slave_state_load(Slave *s, SlaveMethod *method, const unsigned char *data, size_t size,
                             SlaveState *reuse, LogQueue *log);

void slave_state_free(SlaveState *state);

#endif
