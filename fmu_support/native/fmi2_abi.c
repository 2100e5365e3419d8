/*
 * fmi2_abi.c: the FMI 2.0 co-simulation functions of the export library.
 *
 * One copy of the library is the binaries/linux64/<modelIdentifier>.so of an FMU whose
 * resources/ folder holds a PythonFMU model (a subclass of pythonfmu.Fmi2Slave). Every FMI call
 * enters through ENTER, which finds the instance and refuses the call unless the state table
 * (fmi2_states.h) allows it in the instance's state; the call then checks its arguments, runs
 * the slave through the Python bridge (python_bridge.h) and turns the outcome into an FMI 2.0
 * status and state. Messages are queued during the call and passed to the host's logger at its
 * end. fmu_support/native/README.md describes the behaviour (status rules, states, recovery,
 * FMU state format).
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "abi_support.h"
#include "fmi2Functions.h"
#include "fmi2_states.h"
#include "fmu_resources.h"
#include "log_queue.h"
#include "python_bridge.h"

_Static_assert(sizeof(fmi2ValueReference) == sizeof(uint32_t), "value references are passed as uint32_t");
_Static_assert(sizeof(fmi2Integer) == sizeof(int32_t), "integers are passed as int32_t");

#define INSTANCE_MAGIC 0x43434649u /* "CCFI" */
#define STATE_MAGIC 0x43435354u    /* "CCST" */
#define SERIAL_MAGIC "CCFMI2ST"
#define SERIAL_VERSION 1u

/* The slave's methods (pythonfmu.Fmi2Slave's protocol) that the FMI calls run. */
static SlaveMethod SETUP_EXPERIMENT = SLAVE_METHOD("setup_experiment");
static SlaveMethod ENTER_INITIALIZATION_MODE = SLAVE_METHOD("enter_initialization_mode");
static SlaveMethod EXIT_INITIALIZATION_MODE = SLAVE_METHOD("exit_initialization_mode");
static SlaveMethod DO_STEP = SLAVE_METHOD("do_step");
static SlaveMethod TERMINATE = SLAVE_METHOD("terminate");
static SlaveMethod GET_REAL = SLAVE_METHOD("get_real"), SET_REAL = SLAVE_METHOD("set_real");
static SlaveMethod GET_INTEGER = SLAVE_METHOD("get_integer"), SET_INTEGER = SLAVE_METHOD("set_integer");
static SlaveMethod GET_BOOLEAN = SLAVE_METHOD("get_boolean"), SET_BOOLEAN = SLAVE_METHOD("set_boolean");
static SlaveMethod GET_STRING = SLAVE_METHOD("get_string"), SET_STRING = SLAVE_METHOD("set_string");
static SlaveMethod GET_FMU_STATE = SLAVE_METHOD("_get_fmu_state"), SET_FMU_STATE = SLAVE_METHOD("_set_fmu_state");
static SlaveMethod STATE_TO_BYTES = SLAVE_METHOD("_fmu_state_to_bytes");
static SlaveMethod STATE_FROM_BYTES = SLAVE_METHOD("_fmu_state_from_bytes");

typedef struct {
    uint32_t magic;
    char *name;
    char *resources;  /* decoded path of the resources folder, no trailing '/' */
    FmuResources fmu; /* GUID, capabilities and slave module, from resources/ */
    fmi2CallbackFunctions cb;
    int logging_on;
    char **categories;
    size_t n_categories;
    unsigned mode; /* a Mode */
    int setup_done;
    double time;      /* last successful communication point */
    const char *call; /* the FMI function being called, for messages */
    Slave *slave;
    LogQueue log;
} Instance;

typedef struct {
    uint32_t magic;
    SlaveState *slave; /* the slave's _get_fmu_state() */
    unsigned mode;     /* the instance's state machine when the state was saved */
    int setup_done;
    double time;
} State;

/* ------------------------------------------------------------------ logging */
static int category_enabled(const Instance *c, LogStatus status, const char *category) {
    if (status >= LOG_ERROR) return 1; /* errors always reach the host */
    if (!c->logging_on) return 0;
    if (c->n_categories == 0) return 1;
    for (size_t i = 0; i < c->n_categories; i++)
        if (strcmp(c->categories[i], category) == 0) return 1;
    return 0;
}

/* Pass the queued messages to the host's logger and empty the queue. */
static void flush_log(Instance *c) {
    LogQueue q = log_take(&c->log); /* taken first: a logger that calls into this FMU queues anew */
    for (size_t i = 0; i < q.n && c->cb.logger; i++) {
        const LogEntry *e = &q.entries[i];
        const char *category = e->category ? e->category : default_category(e->status);
        /* the FMI 2.0 logger's message is a printf format: '%' doubled */
        char *message = category_enabled(c, e->status, category) ? double_char(e->message, '%') : NULL;
        if (message) c->cb.logger(c->cb.componentEnvironment, c->name, (fmi2Status)e->status, category, message);
        free(message);
    }
    log_free(&q);
}

/* Queue an error message "<instance name>: <text>" (just the text without a name); returns 0. */
static int queue_error(Instance *c, const char *format, ...) __attribute__((format(printf, 2, 3)));

static int queue_error(Instance *c, const char *format, ...) {
    va_list args;
    va_start(args, format);
    queue_named_error(&c->log, c->name, format, args);
    va_end(args);
    return 0;
}

/* ------------------------------------------------------------- call framing */
static Instance *as_instance(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    return (c && c->magic == INSTANCE_MAGIC) ? c : NULL;
}

/* A refusal: the model is not touched and the instance keeps its state. Logged; fmi2Error. */
static fmi2Status refuse(Instance *c, const char *format, ...) __attribute__((format(printf, 2, 3)));

static fmi2Status refuse(Instance *c, const char *format, ...) {
    char text[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    queue_error(c, "%s", text);
    flush_log(c);
    return fmi2Error;
}

/* The instance behind comp, when `function` is allowed in its state; else NULL, after a refusal if
 * comp is an instance. *allowed caches the function's row of STATE_TABLE (0: not looked up yet). */
static Instance *enter(fmi2Component comp, const char *function, atomic_uint *allowed) {
    Instance *c = as_instance(comp);
    if (!c) return NULL; /* no instance, no logger: fmi2Error without a message */
    c->call = function;
    unsigned states = state_rule(STATE_TABLE, sizeof STATE_TABLE / sizeof STATE_TABLE[0], function, allowed);
    if (c->mode & states) return c;
    char expected[160], now[40];
    if (!states) refuse(c, "%s has no row in the state table", function);
    else refuse(c, "%s is not allowed in state '%s' (expected: %s)", function,
                states_text(c->mode, MODE_NAMES, N_MODES, now, sizeof now),
                states_text(states, MODE_NAMES, N_MODES, expected, sizeof expected));
    return NULL;
}

/* Every FMI function that takes an fmi2Component starts here: `c` is its instance. */
#define ENTER_OR_RETURN(comp, refused)                                                    \
    static atomic_uint allowed_states_; /* this function's row of STATE_TABLE, once found */ \
    Instance *c = enter((comp), __func__, &allowed_states_);                               \
    if (!c) return refused

#define ENTER(comp) ENTER_OR_RETURN(comp, fmi2Error)

/* The end of a call that ran the model: a model error puts the instance into the error state. */
static fmi2Status finish(Instance *c, int ok) {
    if (!ok) c->mode = M_ERROR;
    flush_log(c);
    return ok ? fmi2OK : fmi2Error;
}

/* -------------------------------------------------------------- instances */
static Instance *new_instance(fmi2String instanceName, const fmi2CallbackFunctions *functions, int logging_on) {
    Instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->name = strdup(instanceName ? instanceName : "");
    if (!c->name) {
        free(c);
        return NULL;
    }
    c->magic = INSTANCE_MAGIC;
    c->cb = *functions;
    c->logging_on = logging_on;
    c->mode = M_INSTANTIATED;
    c->call = "fmi2Instantiate";
    return c;
}

/* Release the slave and the instance, after passing the last messages to the host's logger. */
static void free_instance(Instance *c) {
    if (c->slave) slave_close(c->slave, &c->log);
    flush_log(c);
    c->magic = 0;
    free(c->name);
    free(c->resources);
    fmu_resources_free(&c->fmu);
    for (size_t i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
    log_free(&c->log);
    free(c);
}

static int check_instantiate_arguments(Instance *c, fmi2String instanceName, fmi2Type fmuType,
                                       fmi2String fmuResourceLocation) {
    if (!instanceName) return queue_error(c, "%s: instanceName is NULL", c->call);
    if (fmuType != fmi2CoSimulation) return queue_error(c, "%s: this FMU supports co-simulation only", c->call);
    if (!fmuResourceLocation) return queue_error(c, "%s: fmuResourceLocation is NULL", c->call);
    return 1;
}

/* The resources folder, and what the library reads there (fmu_resources.h). */
static int read_resources(Instance *c, fmi2String fmuResourceLocation) {
    c->resources = resources_folder(fmuResourceLocation, 0);
    if (!c->resources)
        return queue_error(c, "%s: fmuResourceLocation '%s' is not a file: URI", c->call, fmuResourceLocation);
    static const ResourceKeys KEYS = {"guid", "canGetAndSetFMUstate", "canSerializeFMUstate", NULL};
    char why[8192];
    if (!fmu_resources_read(c->resources, &KEYS, &c->fmu, why, sizeof why))
        return queue_error(c, "%s: %s", c->call, why);
    return 1;
}

static int check_guid(Instance *c, fmi2String fmuGUID) {
    if (fmuGUID && strcmp(fmuGUID, c->fmu.token) == 0) return 1;
    return queue_error(c, "%s: fmuGUID '%s' does not match the GUID '%s' of %s", c->call, fmuGUID ? fmuGUID : "(NULL)",
                       c->fmu.token, c->fmu.model_identifier);
}

static int open_slave(Instance *c, int visible) {
    SlaveSpec spec = {c->name, c->resources, c->fmu.slave_module, "pythonfmu", "Fmi2Slave", visible};
    c->slave = slave_open(&spec, &c->log);
    return c->slave != NULL;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (!functions) return NULL;
    Instance *c = new_instance(instanceName, functions, loggingOn ? 1 : 0);
    if (!c) return NULL;
    if (!check_instantiate_arguments(c, instanceName, fmuType, fmuResourceLocation)
        || !read_resources(c, fmuResourceLocation) || !check_guid(c, fmuGUID) || !open_slave(c, visible ? 1 : 0)) {
        free_instance(c);
        return NULL;
    }
    flush_log(c);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    ENTER_OR_RETURN(comp, );
    free_instance(c);
}

/* ----------------------------------------------------------------- common */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ENTER(comp);
    if (nCategories > 0 && !categories)
        return refuse(c, "%s: categories is NULL with nCategories = %zu", c->call, nCategories);
    for (size_t i = 0; i < nCategories; i++)
        if (!categories[i]) return refuse(c, "%s: category %zu is NULL", c->call, i);
    char **copy = nCategories ? calloc(nCategories, sizeof *copy) : NULL;
    for (size_t i = 0; copy && i < nCategories; i++) {
        copy[i] = strdup(categories[i]);
        if (!copy[i]) {
            for (size_t j = 0; j < i; j++) free(copy[j]);
            free(copy);
            copy = NULL;
        }
    }
    if (nCategories && !copy) return refuse(c, "%s: out of memory", c->call);
    for (size_t i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
    c->categories = copy;
    c->n_categories = nCategories;
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ENTER(comp);
    if (!isfinite(startTime)) return refuse(c, "%s: startTime %g is not finite", c->call, startTime);
    const double args[] = {startTime, stopTime, tolerance};
    const int given[] = {1, stopTimeDefined ? 1 : 0, toleranceDefined ? 1 : 0};
    int ok = slave_call(c->slave, &SETUP_EXPERIMENT, 3, args, given, NULL, &c->log);
    if (ok) {
        c->setup_done = 1;
        c->time = startTime;
    }
    return finish(c, ok);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    ENTER(comp);
    if (!c->setup_done) return refuse(c, "%s: call fmi2SetupExperiment first", c->call);
    int ok = slave_call(c->slave, &ENTER_INITIALIZATION_MODE, 0, NULL, NULL, NULL, &c->log);
    if (ok) c->mode = M_INIT;
    return finish(c, ok);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    ENTER(comp);
    int ok = slave_call(c->slave, &EXIT_INITIALIZATION_MODE, 0, NULL, NULL, NULL, &c->log);
    if (ok) c->mode = M_STEP;
    return finish(c, ok);
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    ENTER(comp);
    int ok = slave_call(c->slave, &TERMINATE, 0, NULL, NULL, NULL, &c->log);
    if (ok) c->mode = M_TERMINATED;
    return finish(c, ok);
}

fmi2Status fmi2Reset(fmi2Component comp) {
    ENTER(comp);
    int ok = slave_renew(c->slave, &c->log);
    if (ok) {
        c->mode = M_INSTANTIATED;
        c->setup_done = 0;
        c->time = 0.0;
    }
    return finish(c, ok);
}

/* ------------------------------------------------------------- get and set */
static fmi2Status get_values(Instance *c, SlaveMethod *method, ValueType type, const fmi2ValueReference vr[],
                             size_t nvr, void *values) {
    if (nvr > 0 && (!vr || !values))
        return refuse(c, "%s: NULL value reference or value array with nvr = %zu", c->call, nvr);
    if (nvr == 0) return fmi2OK;
    return finish(c, slave_get(c->slave, method, type, vr, nvr, values, nvr, &c->log));
}

static fmi2Status set_values(Instance *c, SlaveMethod *method, ValueType type, const fmi2ValueReference vr[],
                             size_t nvr, const void *values) {
    if (nvr > 0 && (!vr || !values))
        return refuse(c, "%s: NULL value reference or value array with nvr = %zu", c->call, nvr);
    if (nvr == 0) return fmi2OK;
    return finish(c, slave_set(c->slave, method, type, vr, nvr, values, nvr, &c->log));
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ENTER(comp);
    return get_values(c, &GET_REAL, VALUE_FLOAT64, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ENTER(comp);
    return get_values(c, &GET_INTEGER, VALUE_INT32, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ENTER(comp);
    return get_values(c, &GET_BOOLEAN, VALUE_INT_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ENTER(comp);
    return get_values(c, &GET_STRING, VALUE_STRING, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ENTER(comp);
    return set_values(c, &SET_REAL, VALUE_FLOAT64, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ENTER(comp);
    return set_values(c, &SET_INTEGER, VALUE_INT32, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ENTER(comp);
    return set_values(c, &SET_BOOLEAN, VALUE_INT_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ENTER(comp);
    return set_values(c, &SET_STRING, VALUE_STRING, vr, nvr, value);
}

/* --------------------------------------------------------------- FMU state */
static State *as_state(fmi2FMUstate s) {
    State *st = (State *)s;
    return (st && st->magic == STATE_MAGIC) ? st : NULL;
}

/* 1 when the FMU declares the state functions (and, with serialize, serialization); else a refusal. */
static int state_supported(Instance *c, int serialize) {
    const char *missing = !c->fmu.can_get_and_set_state ? "canGetAndSetFMUstate"
                          : (serialize && !c->fmu.can_serialize_state) ? "canSerializeFMUstate" : NULL;
    if (missing) refuse(c, "%s is not supported: the modelDescription declares %s=\"false\"", c->call, missing);
    return !missing;
}

/* *FMUstate as a State to store into: NULL when it is NULL; *bad when it is not a state of this library. */
static State *state_to_reuse(fmi2FMUstate *FMUstate, int *bad) {
    State *st = *FMUstate ? as_state(*FMUstate) : NULL;
    *bad = *FMUstate && !st;
    return st;
}

/* Store a saved or loaded slave state and its machine state into reuse or a new State, into *FMUstate. */
static fmi2Status keep_state(Instance *c, State *reuse, SlaveState *saved, unsigned mode, int setup_done, double time,
                             fmi2FMUstate *FMUstate) {
    if (!saved) return finish(c, 0);
    State *st = reuse ? reuse : calloc(1, sizeof *st);
    if (!st) {
        slave_state_free(saved);
        return refuse(c, "%s: out of memory", c->call);
    }
    *st = (State){STATE_MAGIC, saved, mode, setup_done, time};
    *FMUstate = st;
    return finish(c, 1);
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    ENTER(comp);
    if (!state_supported(c, 0)) return fmi2Error;
    if (!FMUstate) return refuse(c, "%s: FMUstate is NULL", c->call);
    int bad;
    State *reuse = state_to_reuse(FMUstate, &bad);
    if (bad) return refuse(c, "%s: *FMUstate is not a state of this library", c->call);
    SlaveState *saved = slave_state_save(c->slave, &GET_FMU_STATE, reuse ? reuse->slave : NULL, &c->log);
    return keep_state(c, reuse, saved, c->mode, c->setup_done, c->time, FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate) {
    ENTER(comp);
    if (!state_supported(c, 0)) return fmi2Error;
    State *st = as_state(FMUstate);
    if (!st) return refuse(c, "%s: FMUstate is NULL or not a state of this library", c->call);
    int ok = slave_state_restore(c->slave, &SET_FMU_STATE, st->slave, &c->log);
    if (ok) {
        c->mode = st->mode;
        c->setup_done = st->setup_done;
        c->time = st->time;
    }
    return finish(c, ok);
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    ENTER(comp);
    if (!state_supported(c, 0)) return fmi2Error;
    if (!FMUstate) return refuse(c, "%s: FMUstate is NULL", c->call);
    if (!*FMUstate) return fmi2OK;
    State *st = as_state(*FMUstate);
    if (!st) return refuse(c, "%s: *FMUstate is not a state of this library", c->call);
    slave_state_free(st->slave);
    st->magic = 0;
    free(st);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Serialized layout (integers little-endian): "CCFMI2ST", u32 version, u32 mode, u32 setup_done,
 * u64 bits of time, u32 GUID length, GUID bytes, u64 payload length, payload (_fmu_state_to_bytes). */
static size_t header_size(const Instance *c) { return 8 + 4 + 4 + 4 + 8 + 4 + strlen(c->fmu.token) + 8; }

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size) {
    ENTER(comp);
    if (!state_supported(c, 1)) return fmi2Error;
    State *st = as_state(FMUstate);
    if (!st || !size)
        return refuse(c, "%s: FMUstate or size is NULL (or not a state of this library)", c->call);
    const unsigned char *payload;
    size_t n;
    int ok = slave_state_bytes(c->slave, &STATE_TO_BYTES, st->slave, &payload, &n, &c->log);
    if (ok) *size = header_size(c) + n;
    return finish(c, ok);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ENTER(comp);
    if (!state_supported(c, 1)) return fmi2Error;
    State *st = as_state(FMUstate);
    if (!st || !serializedState)
        return refuse(c, "%s: FMUstate or serializedState is NULL (or not a state of this library)", c->call);
    const unsigned char *payload;
    size_t n;
    if (!slave_state_bytes(c->slave, &STATE_TO_BYTES, st->slave, &payload, &n, &c->log)) return finish(c, 0);
    size_t gl = strlen(c->fmu.token);
    if (size < header_size(c) + n)
        return refuse(c, "%s: size %zu is smaller than the serialized size %zu (fmi2SerializedFMUstateSize)", c->call,
                      size, header_size(c) + n);
    unsigned char *p = (unsigned char *)serializedState;
    uint64_t tbits;
    memcpy(&tbits, &st->time, sizeof tbits);
    memcpy(p, SERIAL_MAGIC, 8);
    put_u32(p + 8, SERIAL_VERSION);
    put_u32(p + 12, st->mode);
    put_u32(p + 16, (uint32_t)st->setup_done);
    put_u64(p + 20, tbits);
    put_u32(p + 28, (uint32_t)gl);
    memcpy(p + 32, c->fmu.token, gl);
    put_u64(p + 32 + gl, n);
    memcpy(p + 40 + gl, payload, n);
    return finish(c, 1);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ENTER(comp);
    if (!state_supported(c, 1)) return fmi2Error;
    if (!serializedState || !FMUstate) return refuse(c, "%s: serializedState or FMUstate is NULL", c->call);
    int bad;
    State *reuse = state_to_reuse(FMUstate, &bad);
    if (bad) return refuse(c, "%s: *FMUstate is not a state of this library", c->call);
    const unsigned char *p = (const unsigned char *)serializedState;
    if (size < 40 || memcmp(p, SERIAL_MAGIC, 8) != 0 || get_u32(p + 8) != SERIAL_VERSION)
        return refuse(c, "%s: not a serialized state of this library (format %u)", c->call, SERIAL_VERSION);
    uint32_t mode = get_u32(p + 12), setup = get_u32(p + 16), gl = get_u32(p + 28);
    if (gl > size - 40 || get_u64(p + 32 + gl) != size - 40 - gl) return refuse(c, "%s: truncated state", c->call);
    if (mode != M_INSTANTIATED && mode != M_INIT && mode != M_STEP && mode != M_TERMINATED && mode != M_ERROR)
        return refuse(c, "%s: invalid state (mode %u)", c->call, mode);
    if (gl != strlen(c->fmu.token) || memcmp(p + 32, c->fmu.token, gl) != 0)
        return refuse(c, "%s: the state belongs to an FMU with another GUID (%.*s)", c->call, (int)gl,
                      (const char *)(p + 32));
    double time;
    uint64_t tbits = get_u64(p + 20);
    memcpy(&time, &tbits, sizeof time);
    SlaveState *loaded = slave_state_load(c->slave, &STATE_FROM_BYTES, p + 40 + gl, size - 40 - gl,
                                          reuse ? reuse->slave : NULL, &c->log);
    return keep_state(c, reuse, loaded, mode, setup ? 1 : 0, time, FMUstate);
}

/* ----------------------------------------------------------- not supported */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    ENTER(comp);
    return refuse(c, "%s is not supported", c->call);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    ENTER(comp);
    return refuse(c, "%s is not supported (canInterpolateInputs=\"false\")", c->call);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    ENTER(comp);
    return refuse(c, "%s is not supported (maxOutputDerivativeOrder=0)", c->call);
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    ENTER(comp);
    return refuse(c, "%s is not supported: fmi2DoStep is synchronous", c->call);
}

/* ---------------------------------------------------------------- stepping */
fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(comp);
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (!isfinite(t) || !isfinite(h) || h <= 0.0)
        return refuse(c, "%s: expected a finite currentCommunicationPoint and a finite communicationStepSize > 0, "
                      "got %.17g and %.17g", c->call, t, h);
    const double args[] = {t, h};
    int accepted = 0;
    int ok = slave_call(c->slave, &DO_STEP, 2, args, NULL, &accepted, &c->log);
    if (ok && !accepted)
        queue_error(c, "%s: the model refused the step from t = %.17g s with h = %.17g s (do_step returned False)",
                    c->call, t, h);
    if (ok && accepted) c->time = t + h;
    return finish(c, ok && accepted);
}

/* ----------------------------------------------------------- status inquiry */
fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    ENTER(comp);
    return fmi2Discard; /* fmi2DoStepStatus exists only for asynchronous steps (fmi2Pending) */
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    ENTER(comp);
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    if (!value) return refuse(c, "%s: value is NULL", c->call);
    *value = c->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    ENTER(comp);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    ENTER(comp);
    if (s != fmi2Terminated) return fmi2Discard;
    if (!value) return refuse(c, "%s: value is NULL", c->call);
    *value = fmi2False; /* the slave never asks to end the simulation (no fmi2Discard from fmi2DoStep) */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    ENTER(comp);
    return fmi2Discard;
}
