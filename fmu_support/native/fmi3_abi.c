/*
 * fmi3_abi.c: the FMI 3.0 co-simulation functions of the export library.
 *
 * One copy of the library is the binaries/x86_64-linux/<modelIdentifier>.so of an FMU whose
 * resources/ folder holds a PythonFMU3 model (a subclass of pythonfmu3.Fmi3SlaveBase). Every FMI
 * call enters through ENTER, which finds the instance and refuses the call unless the state table
 * (fmi3_states.h) allows it in the instance's state; the call then checks its arguments, runs the
 * slave through the Python bridge (python_bridge.h) and turns the outcome into an FMI 3.0 status
 * and state. Every fmi3Error leaves the instance Terminated, as the standard's state machine says.
 * Messages are queued during the call and passed to the host's logger at its end.
 * fmu_support/native/README.md describes the behaviour (states, Event Mode, status rules, FMU
 * state format).
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "abi_support.h"
#include "fmi3Functions.h"
#include "fmi3_states.h"
#include "fmu_resources.h"
#include "log_queue.h"
#include "python_bridge.h"

_Static_assert(sizeof(fmi3ValueReference) == sizeof(uint32_t), "value references are passed as uint32_t");
_Static_assert(sizeof(fmi3Int32) == sizeof(int32_t), "Int32 values are passed as int32_t");

#define INSTANCE_MAGIC 0x43434633u /* "CCF3" */
#define STATE_MAGIC 0x43435333u    /* "CCS3" */
#define SERIAL_MAGIC "CCFMI3ST"
#define SERIAL_VERSION 1u
#define STOP_TOLERANCE 1e-9 /* relative: how far past stopTime a step may end (the importer's rounding) */

/* The slave's methods (PythonFMU3's protocol) that the FMI calls run. */
static SlaveMethod SETUP_EXPERIMENT = SLAVE_METHOD("setup_experiment");
static SlaveMethod ENTER_INITIALIZATION_MODE = SLAVE_METHOD("enter_initialization_mode");
static SlaveMethod EXIT_INITIALIZATION_MODE = SLAVE_METHOD("exit_initialization_mode");
static SlaveMethod DO_STEP = SLAVE_METHOD("do_step");
static SlaveMethod UPDATE_DISCRETE_STATES = SLAVE_METHOD("update_discrete_states");
static SlaveMethod TERMINATE = SLAVE_METHOD("terminate");
static SlaveMethod GET_FLOAT64 = SLAVE_METHOD("get_float64"), SET_FLOAT64 = SLAVE_METHOD("set_float64");
static SlaveMethod GET_INT32 = SLAVE_METHOD("get_int32"), SET_INT32 = SLAVE_METHOD("set_int32");
static SlaveMethod GET_BOOLEAN = SLAVE_METHOD("get_boolean"), SET_BOOLEAN = SLAVE_METHOD("set_boolean");
static SlaveMethod GET_STRING = SLAVE_METHOD("get_string"), SET_STRING = SLAVE_METHOD("set_string");
static SlaveMethod GET_FMU_STATE = SLAVE_METHOD("_get_fmu_state"), SET_FMU_STATE = SLAVE_METHOD("_set_fmu_state");
static SlaveMethod STATE_TO_BYTES = SLAVE_METHOD("_fmu_state_to_bytes");
static SlaveMethod STATE_FROM_BYTES = SLAVE_METHOD("_fmu_state_from_bytes");

/* The fields read from do_step's result (an Fmi3StepResult) and update_discrete_states' result. */
enum { STEP_STATUS, STEP_EVENT, STEP_TERMINATE, N_STEP_FIELDS };
static SlaveMethod STEP_FIELDS[N_STEP_FIELDS] = {SLAVE_METHOD("status"), SLAVE_METHOD("eventHandlingNeeded"),
                                                 SLAVE_METHOD("terminateSimulation")};
enum { UPDATE_AGAIN, UPDATE_TERMINATE, UPDATE_NEXT_DEFINED, UPDATE_NEXT, N_UPDATE_FIELDS };
static SlaveMethod UPDATE_FIELDS[N_UPDATE_FIELDS] = {
    SLAVE_METHOD("discreteStatesNeedUpdate"), SLAVE_METHOD("terminateSimulation"),
    SLAVE_METHOD("nextEventTimeDefined"), SLAVE_METHOD("nextEventTime")};

/* The log categories of the modelDescription (PythonFMU3's), by bit. */
static const char *const CATEGORIES[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
                                         "logAll"};
#define N_CATEGORIES (sizeof CATEGORIES / sizeof CATEGORIES[0])
#define ALL_CATEGORIES ((1u << N_CATEGORIES) - 1u)

typedef struct {
    uint32_t magic;
    char *name;
    char *resources;  /* the resources folder, no trailing '/' */
    FmuResources fmu; /* instantiation token, capabilities and slave module, from resources/ */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback logger;
    unsigned categories; /* the enabled log categories, bits of CATEGORIES */
    unsigned mode;       /* a State3 */
    int event_mode_used;
    int stop_defined;
    double stop_time;
    double time;           /* the FMU's time: the start time, then the end of the last step */
    int set_in_step_mode;  /* an fmi3Set* in Step Mode since the last fmi3DoStep: an fmi3Get* is refused */
    const char *call;      /* the FMI function being called, for messages */
    Slave *slave;
    LogQueue log;
} Instance;

typedef struct {
    uint32_t magic;
    SlaveState *slave; /* the slave's _get_fmu_state() */
    unsigned mode;     /* the instance's state when the FMU state was saved */
    int stop_defined;
    double stop_time;
    double time;
} State;

/* ------------------------------------------------------------------ logging */
static int category_index(const char *category) {
    for (size_t i = 0; category && i < N_CATEGORIES; i++)
        if (strcmp(CATEGORIES[i], category) == 0) return (int)i;
    return -1;
}

/* Pass the queued messages to the host's logger (those of enabled categories) and empty the queue. */
static void flush_log(Instance *c) {
    LogQueue q = log_take(&c->log); /* taken first: a logger that calls into this FMU queues anew */
    for (size_t i = 0; i < q.n && c->logger; i++) {
        const LogEntry *e = &q.entries[i];
        int k = category_index(e->category); /* a category the modelDescription does not declare: the status's */
        const char *category = k >= 0 ? e->category : default_category(e->status);
        if (!(c->categories & (1u << category_index(category)))) continue;
        /* '#' starts a value reference in an FMI 3.0 message: a plain '#' is doubled */
        char *message = double_char(e->message, '#');
        if (message) c->logger(c->environment, (fmi3Status)e->status, category, message);
        free(message);
    }
    log_free(&q);
}

/* Queue an error message "<instance name>: <text>"; returns 0. */
static int queue_error(Instance *c, const char *format, ...) __attribute__((format(printf, 2, 3)));

static int queue_error(Instance *c, const char *format, ...) {
    va_list args;
    va_start(args, format);
    queue_named_error(&c->log, c->name, format, args);
    va_end(args);
    return 0;
}

/* ------------------------------------------------------------- call framing */
static Instance *as_instance(fmi3Instance instance) {
    Instance *c = (Instance *)instance;
    return (c && c->magic == INSTANCE_MAGIC) ? c : NULL;
}

/* A refused call: the model is not touched; logged; fmi3Error, after which the instance is Terminated. */
static fmi3Status refuse(Instance *c, const char *format, ...) __attribute__((format(printf, 2, 3)));

static fmi3Status refuse(Instance *c, const char *format, ...) {
    va_list args;
    va_start(args, format);
    queue_named_error(&c->log, c->name, format, args);
    va_end(args);
    c->mode = S_TERMINATED;
    flush_log(c);
    return fmi3Error;
}

/* The instance behind `instance`, when `function` is allowed in its state; else NULL, after a refusal if it
 * is an instance. *allowed caches the function's row of STATE3_TABLE. */
static Instance *enter(fmi3Instance instance, const char *function, atomic_uint *allowed) {
    Instance *c = as_instance(instance);
    if (!c) return NULL; /* no instance, no logger: fmi3Error without a message */
    c->call = function;
    unsigned states = state_rule(STATE3_TABLE, sizeof STATE3_TABLE / sizeof STATE3_TABLE[0], function, allowed);
    if (c->mode & states) return c;
    char expected[200], now[40];
    if (!states) refuse(c, "%s has no row in the state table", function);
    else refuse(c, "%s is not allowed in %s (expected: %s)", function,
                states_text(c->mode, STATE3_NAMES, N_STATES3, now, sizeof now),
                states_text(states, STATE3_NAMES, N_STATES3, expected, sizeof expected));
    return NULL;
}

/* Every FMI function that takes an fmi3Instance starts here: `c` is its instance. */
#define ENTER_OR_RETURN(instance, refused)                                                  \
    static atomic_uint allowed_states_; /* this function's row of STATE3_TABLE, once found */ \
    Instance *c = enter((instance), __func__, &allowed_states_);                             \
    if (!c) return refused

#define ENTER(instance) ENTER_OR_RETURN(instance, fmi3Error)

/* The end of a call that ran the model: an error leaves the instance Terminated. */
static fmi3Status finish(Instance *c, int ok) {
    if (!ok) c->mode = S_TERMINATED;
    flush_log(c);
    return ok ? fmi3OK : fmi3Error;
}

/* -------------------------------------------------------------- instances */
static int blank(const char *s) {
    for (; s && *s; s++)
        if (*s != ' ' && *s != '\t' && *s != '\n' && *s != '\r') return 0;
    return 1;
}

/* A new instance named instanceName (messages start with it; a blank name is none). */
static Instance *new_instance(fmi3String instanceName, fmi3InstanceEnvironment environment,
                              fmi3LogMessageCallback logger) {
    Instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->name = strdup(blank(instanceName) ? "" : instanceName);
    if (!c->name) {
        free(c);
        return NULL;
    }
    c->magic = INSTANCE_MAGIC;
    c->environment = environment;
    c->logger = logger;
    c->categories = ALL_CATEGORIES; /* why instantiation fails is always logged */
    c->mode = S_INSTANTIATED;
    c->call = "fmi3InstantiateCoSimulation";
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
    log_free(&c->log);
    free(c);
}

static int check_instantiate_arguments(Instance *c, fmi3String instanceName, fmi3String token,
                                       fmi3String resourcePath, size_t nRequired) {
    if (blank(instanceName)) return queue_error(c, "%s: instanceName is NULL or blank", c->call);
    if (!token) return queue_error(c, "%s: instantiationToken is NULL", c->call);
    if (!resourcePath)
        return queue_error(c, "%s: resourcePath is NULL: the FMU runs the Python code in its resources folder",
                           c->call);
    if (nRequired > 0)
        return queue_error(c, "%s: %zu requiredIntermediateVariables given: no variable has intermediateUpdate=\"true\"",
                           c->call, nRequired);
    return 1;
}

/* The resources folder, and what the library reads there (fmu_resources.h). */
static int read_resources(Instance *c, fmi3String resourcePath) {
    static const ResourceKeys KEYS = {"instantiationToken", "canGetAndSetFMUState", "canSerializeFMUState",
                                      "hasEventMode"};
    c->resources = resources_folder(resourcePath, 1);
    if (!c->resources) return queue_error(c, "%s: resourcePath '%s' cannot be read as a folder", c->call, resourcePath);
    char why[8192];
    if (!fmu_resources_read(c->resources, &KEYS, &c->fmu, why, sizeof why))
        return queue_error(c, "%s: %s", c->call, why);
    return 1;
}

static int check_token(Instance *c, fmi3String token) {
    if (strcmp(token, c->fmu.token) == 0) return 1;
    return queue_error(c, "%s: instantiationToken '%s' does not match the token '%s' of %s", c->call, token,
                       c->fmu.token, c->fmu.model_identifier);
}

static int open_slave(Instance *c, int visible) {
    SlaveSpec spec = {c->name, c->resources, c->fmu.slave_module, "pythonfmu3", "Fmi3SlaveBase", visible};
    c->slave = slave_open(&spec, &c->log);
    return c->slave != NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)earlyReturnAllowed, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    Instance *c = new_instance(instanceName, instanceEnvironment, logMessage);
    if (!c) return NULL;
    int ok = check_instantiate_arguments(c, instanceName, instantiationToken, resourcePath,
                                         nRequiredIntermediateVariables)
             && read_resources(c, resourcePath) && check_token(c, instantiationToken);
    if (ok && eventModeUsed && !c->fmu.has_event_mode)
        ok = queue_error(c, "%s: eventModeUsed = fmi3True, but %s declares hasEventMode=\"false\"", c->call,
                         c->fmu.model_identifier);
    if (!ok || !open_slave(c, visible ? 1 : 0)) {
        free_instance(c);
        return NULL;
    }
    c->event_mode_used = eventModeUsed ? 1 : 0;
    c->categories = loggingOn ? ALL_CATEGORIES : 0u;
    flush_log(c);
    return c;
}

static fmi3Instance instantiate_other(fmi3String instanceName, fmi3InstanceEnvironment environment,
                                      fmi3LogMessageCallback logMessage, const char *function, const char *kind) {
    Instance *c = new_instance(instanceName, environment, logMessage);
    if (!c) return NULL;
    c->call = function;
    queue_error(c, "%s: this FMU supports %s only", function, kind);
    free_instance(c);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    return instantiate_other(instanceName, instanceEnvironment, logMessage, __func__, "Co-Simulation");
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn, (void)clockUpdate;
    (void)lockPreemption, (void)unlockPreemption;
    return instantiate_other(instanceName, instanceEnvironment, logMessage, __func__, "Co-Simulation");
}

void fmi3FreeInstance(fmi3Instance instance) {
    ENTER_OR_RETURN(instance, );
    free_instance(c);
}

/* ----------------------------------------------------------------- common */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ENTER(instance);
    if (nCategories == 0) {
        c->categories = loggingOn ? ALL_CATEGORIES : 0u;
        return fmi3OK;
    }
    if (!categories) return refuse(c, "%s: categories is NULL with nCategories = %zu", c->call, nCategories);
    unsigned bits = 0;
    for (size_t i = 0; i < nCategories; i++) {
        int k = category_index(categories[i]);
        if (k < 0)
            return refuse(c, "%s: category '%s' is not one of the modelDescription's LogCategories", c->call,
                          categories[i] ? categories[i] : "(NULL)");
        bits |= 1u << k;
    }
    c->categories = loggingOn ? (c->categories | bits) : (c->categories & ~bits);
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance;
    ENTER(instance);
    if (!isfinite(startTime)) return refuse(c, "%s: startTime %.17g is not finite", c->call, startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return refuse(c, "%s: stopTime %.17g is not finite and >= startTime %.17g", c->call, stopTime, startTime);
    int ok = slave_call(c->slave, &SETUP_EXPERIMENT, 1, &startTime, NULL, NULL, &c->log)
             && slave_call(c->slave, &ENTER_INITIALIZATION_MODE, 0, NULL, NULL, NULL, &c->log);
    if (ok) {
        c->mode = S_INIT;
        c->time = startTime;
        c->stop_defined = stopTimeDefined ? 1 : 0;
        c->stop_time = stopTimeDefined ? stopTime : 0.0;
    }
    return finish(c, ok);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(instance);
    int ok = slave_call(c->slave, &EXIT_INITIALIZATION_MODE, 0, NULL, NULL, NULL, &c->log);
    if (ok) c->mode = c->event_mode_used ? S_EVENT : S_STEP;
    return finish(c, ok);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ENTER(instance);
    if (!c->event_mode_used)
        return refuse(c, "%s is not allowed: the instance was instantiated with eventModeUsed = fmi3False", c->call);
    c->mode = S_EVENT;
    c->set_in_step_mode = 0;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER(instance);
    int ok = slave_call(c->slave, &TERMINATE, 0, NULL, NULL, NULL, &c->log);
    c->mode = S_TERMINATED;
    return finish(c, ok);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER(instance);
    int ok = slave_renew(c->slave, &c->log);
    if (ok) {
        c->mode = S_INSTANTIATED;
        c->time = c->stop_time = 0.0;
        c->stop_defined = c->set_in_step_mode = 0;
    }
    return finish(c, ok);
}

/* ------------------------------------------------------------- get and set */
/* The arguments of a getter or setter: arrays given, one value per value reference (every variable is a scalar),
 * and in Step Mode no get after a set without fmi3DoStep. 1, or 0 after a refusal. */
static int check_access(Instance *c, const fmi3ValueReference vr[], size_t nvr, const void *values, size_t nValues,
                        int get) {
    if (nvr > 0 && (!vr || !values)) {
        refuse(c, "%s: NULL valueReferences or values with nValueReferences = %zu", c->call, nvr);
        return 0;
    }
    if (nValues != nvr) {
        refuse(c, "%s: nValues = %zu for nValueReferences = %zu: every variable of this FMU is a scalar", c->call,
               nValues, nvr);
        return 0;
    }
    if (get && c->mode == S_STEP && c->set_in_step_mode) {
        refuse(c, "%s after an fmi3Set call without fmi3DoStep in between is not allowed in Step Mode (FMI 3.0); "
               "to read outputs that depend on inputs just set, set and get them in Event Mode", c->call);
        return 0;
    }
    return 1;
}

static fmi3Status get_values(Instance *c, SlaveMethod *method, ValueType type, const fmi3ValueReference vr[],
                             size_t nvr, void *values, size_t nValues) {
    if (!check_access(c, vr, nvr, values, nValues, 1)) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    return finish(c, slave_get(c->slave, method, type, vr, nvr, values, nValues, &c->log));
}

static fmi3Status set_values(Instance *c, SlaveMethod *method, ValueType type, const fmi3ValueReference vr[],
                             size_t nvr, const void *values, size_t nValues) {
    if (!check_access(c, vr, nvr, values, nValues, 0)) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    if (c->mode == S_STEP) c->set_in_step_mode = 1;
    return finish(c, slave_set(c->slave, method, type, vr, nvr, values, nValues, &c->log));
}

/* A getter or setter of a type this FMU declares no variable of: any value reference is unknown. */
static fmi3Status no_variables(Instance *c, const char *type, const fmi3ValueReference vr[], size_t nvr,
                               const void *values, size_t nValues, int get) {
    if (!check_access(c, vr, nvr, values, nValues, get)) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    return refuse(c, "%s: no %s variable has valueReference %u (this FMU has none)", c->call, type, vr[0]);
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    ENTER(instance);
    return get_values(c, &GET_FLOAT64, VALUE_FLOAT64, valueReferences, nValueReferences, values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    ENTER(instance);
    return set_values(c, &SET_FLOAT64, VALUE_FLOAT64, valueReferences, nValueReferences, values, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    ENTER(instance);
    return get_values(c, &GET_INT32, VALUE_INT32, valueReferences, nValueReferences, values, nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    ENTER(instance);
    return set_values(c, &SET_INT32, VALUE_INT32, valueReferences, nValueReferences, values, nValues);
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    ENTER(instance);
    return get_values(c, &GET_STRING, VALUE_STRING, valueReferences, nValueReferences, values, nValues);
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3String values[], size_t nValues) {
    ENTER(instance);
    return set_values(c, &SET_STRING, VALUE_STRING, valueReferences, nValueReferences, values, nValues);
}

/* fmi3Boolean is a C bool; the bridge passes booleans as ints. */
fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    ENTER(instance);
    if (!check_access(c, valueReferences, nValueReferences, values, nValues, 1)) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    int *ints = calloc(nValues, sizeof *ints);
    if (!ints) return refuse(c, "%s: out of memory", c->call);
    int ok = slave_get(c->slave, &GET_BOOLEAN, VALUE_INT_BOOLEAN, valueReferences, nValueReferences, ints, nValues,
                       &c->log);
    for (size_t i = 0; ok && i < nValues; i++) values[i] = ints[i] != 0;
    free(ints);
    return finish(c, ok);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    ENTER(instance);
    if (!check_access(c, valueReferences, nValueReferences, values, nValues, 0)) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    int *ints = calloc(nValues, sizeof *ints);
    if (!ints) return refuse(c, "%s: out of memory", c->call);
    for (size_t i = 0; i < nValues; i++) ints[i] = values[i] ? 1 : 0;
    if (c->mode == S_STEP) c->set_in_step_mode = 1;
    int ok = slave_set(c->slave, &SET_BOOLEAN, VALUE_INT_BOOLEAN, valueReferences, nValueReferences, ints, nValues,
                       &c->log);
    free(ints);
    return finish(c, ok);
}

/* The types the FMUs declare no variable of. */
#define NO_VARIABLES(Type, CType)                                                                                  \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[],                    \
                             size_t nValueReferences, CType values[], size_t nValues) {                           \
        ENTER(instance);                                                                                            \
        return no_variables(c, #Type, valueReferences, nValueReferences, values, nValues, 1);                      \
    }                                                                                                               \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[],                    \
                             size_t nValueReferences, const CType values[], size_t nValues) {                     \
        ENTER(instance);                                                                                            \
        return no_variables(c, #Type, valueReferences, nValueReferences, values, nValues, 0);                      \
    }

NO_VARIABLES(Float32, fmi3Float32)
NO_VARIABLES(Int8, fmi3Int8)
NO_VARIABLES(UInt8, fmi3UInt8)
NO_VARIABLES(Int16, fmi3Int16)
NO_VARIABLES(UInt16, fmi3UInt16)
NO_VARIABLES(UInt32, fmi3UInt32)
NO_VARIABLES(Int64, fmi3Int64)
NO_VARIABLES(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    ENTER(instance);
    if (nValueReferences > 0 && !valueSizes) return refuse(c, "%s: valueSizes is NULL", c->call);
    return no_variables(c, "Binary", valueReferences, nValueReferences, values, nValues, 1);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    ENTER(instance);
    if (nValueReferences > 0 && !valueSizes) return refuse(c, "%s: valueSizes is NULL", c->call);
    return no_variables(c, "Binary", valueReferences, nValueReferences, values, nValues, 0);
}

/* --------------------------------------------------------------- FMU state */
static State *as_state(fmi3FMUState s) {
    State *st = (State *)s;
    return (st && st->magic == STATE_MAGIC) ? st : NULL;
}

/* 1 when the FMU declares the state functions (and, with serialize, serialization); else a refusal. */
static int state_supported(Instance *c, int serialize) {
    const char *missing = !c->fmu.can_get_and_set_state ? "canGetAndSetFMUState"
                          : (serialize && !c->fmu.can_serialize_state) ? "canSerializeFMUState" : NULL;
    if (missing) refuse(c, "%s is not supported: the modelDescription declares %s=\"false\"", c->call, missing);
    return !missing;
}

/* *FMUState as a State to store into: NULL when it is NULL; *bad when it is not a state of this library. */
static State *state_to_reuse(fmi3FMUState *FMUState, int *bad) {
    State *st = *FMUState ? as_state(*FMUState) : NULL;
    *bad = *FMUState && !st;
    return st;
}

/* Store a saved or loaded slave state and the instance's into reuse or a new State, into *FMUState. */
static fmi3Status keep_state(Instance *c, State *reuse, SlaveState *saved, const State *fields, fmi3FMUState *FMUState) {
    if (!saved) return finish(c, 0);
    State *st = reuse ? reuse : calloc(1, sizeof *st);
    if (!st) {
        slave_state_free(saved);
        return refuse(c, "%s: out of memory", c->call);
    }
    *st = *fields;
    st->magic = STATE_MAGIC;
    st->slave = saved;
    *FMUState = st;
    return finish(c, 1);
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER(instance);
    if (!state_supported(c, 0)) return fmi3Error;
    if (!FMUState) return refuse(c, "%s: FMUState is NULL", c->call);
    int bad;
    State *reuse = state_to_reuse(FMUState, &bad);
    if (bad) return refuse(c, "%s: *FMUState is not a state of this library", c->call);
    SlaveState *saved = slave_state_save(c->slave, &GET_FMU_STATE, reuse ? reuse->slave : NULL, &c->log);
    State fields = {0, NULL, c->mode, c->stop_defined, c->stop_time, c->time};
    return keep_state(c, reuse, saved, &fields, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ENTER(instance);
    if (!state_supported(c, 0)) return fmi3Error;
    State *st = as_state(FMUState);
    if (!st) return refuse(c, "%s: FMUState is NULL or not a state of this library", c->call);
    if (st->mode == S_EVENT && !c->event_mode_used)
        return refuse(c, "%s: the state was saved in Event Mode, and this instance does not use Event Mode", c->call);
    int ok = slave_state_restore(c->slave, &SET_FMU_STATE, st->slave, &c->log);
    if (ok) {
        c->mode = st->mode;
        c->stop_defined = st->stop_defined;
        c->stop_time = st->stop_time;
        c->time = st->time;
        c->set_in_step_mode = 0;
    }
    return finish(c, ok);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER(instance);
    if (!state_supported(c, 0)) return fmi3Error;
    if (!FMUState) return refuse(c, "%s: FMUState is NULL", c->call);
    if (!*FMUState) return fmi3OK;
    State *st = as_state(*FMUState);
    if (!st) return refuse(c, "%s: *FMUState is not a state of this library", c->call);
    slave_state_free(st->slave);
    st->magic = 0;
    free(st);
    *FMUState = NULL;
    return fmi3OK;
}

/* Serialized layout (integers little-endian): "CCFMI3ST", u32 version, u32 state, u32 stop defined,
 * u64 bits of the time, u64 bits of the stop time, u32 token length, token bytes, u64 payload length,
 * payload (_fmu_state_to_bytes). */
#define FIXED_HEADER 48u
static size_t header_size(const Instance *c) { return FIXED_HEADER + strlen(c->fmu.token); }

static int valid_state(uint32_t mode) {
    return mode == S_INSTANTIATED || mode == S_INIT || mode == S_EVENT || mode == S_STEP || mode == S_TERMINATED;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    ENTER(instance);
    if (!state_supported(c, 1)) return fmi3Error;
    State *st = as_state(FMUState);
    if (!st || !size) return refuse(c, "%s: FMUState or size is NULL (or not a state of this library)", c->call);
    const unsigned char *payload;
    size_t n;
    int ok = slave_state_bytes(c->slave, &STATE_TO_BYTES, st->slave, &payload, &n, &c->log);
    if (ok) *size = header_size(c) + n;
    return finish(c, ok);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    ENTER(instance);
    if (!state_supported(c, 1)) return fmi3Error;
    State *st = as_state(FMUState);
    if (!st || !serializedState)
        return refuse(c, "%s: FMUState or serializedState is NULL (or not a state of this library)", c->call);
    const unsigned char *payload;
    size_t n;
    if (!slave_state_bytes(c->slave, &STATE_TO_BYTES, st->slave, &payload, &n, &c->log)) return finish(c, 0);
    size_t tl = strlen(c->fmu.token);
    if (size < header_size(c) + n)
        return refuse(c, "%s: size %zu is smaller than the serialized size %zu (fmi3SerializedFMUStateSize)", c->call,
                      size, header_size(c) + n);
    unsigned char *p = serializedState;
    uint64_t tbits, sbits;
    memcpy(&tbits, &st->time, sizeof tbits);
    memcpy(&sbits, &st->stop_time, sizeof sbits);
    memcpy(p, SERIAL_MAGIC, 8);
    put_u32(p + 8, SERIAL_VERSION);
    put_u32(p + 12, st->mode);
    put_u32(p + 16, (uint32_t)st->stop_defined);
    put_u64(p + 20, tbits);
    put_u64(p + 28, sbits);
    put_u32(p + 36, (uint32_t)tl);
    memcpy(p + 40, c->fmu.token, tl);
    put_u64(p + 40 + tl, n);
    memcpy(p + FIXED_HEADER + tl, payload, n);
    return finish(c, 1);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    ENTER(instance);
    if (!state_supported(c, 1)) return fmi3Error;
    if (!serializedState || !FMUState) return refuse(c, "%s: serializedState or FMUState is NULL", c->call);
    int bad;
    State *reuse = state_to_reuse(FMUState, &bad);
    if (bad) return refuse(c, "%s: *FMUState is not a state of this library", c->call);
    const unsigned char *p = serializedState;
    if (size < FIXED_HEADER || memcmp(p, SERIAL_MAGIC, 8) != 0 || get_u32(p + 8) != SERIAL_VERSION)
        return refuse(c, "%s: not a serialized state of this library (format %u)", c->call, SERIAL_VERSION);
    uint32_t mode = get_u32(p + 12), stop_defined = get_u32(p + 16), tl = get_u32(p + 36);
    if (tl > size - FIXED_HEADER || get_u64(p + 40 + tl) != size - FIXED_HEADER - tl)
        return refuse(c, "%s: truncated state", c->call);
    if (!valid_state(mode)) return refuse(c, "%s: invalid state (%u)", c->call, mode);
    if (tl != strlen(c->fmu.token) || memcmp(p + 40, c->fmu.token, tl) != 0)
        return refuse(c, "%s: the state belongs to an FMU with another instantiation token (%.*s)", c->call, (int)tl,
                      (const char *)(p + 40));
    State fields = {0, NULL, mode, stop_defined ? 1 : 0, 0.0, 0.0};
    uint64_t tbits = get_u64(p + 20), sbits = get_u64(p + 28);
    memcpy(&fields.time, &tbits, sizeof fields.time);
    memcpy(&fields.stop_time, &sbits, sizeof fields.stop_time);
    SlaveState *loaded = slave_state_load(c->slave, &STATE_FROM_BYTES, p + FIXED_HEADER + tl,
                                          size - FIXED_HEADER - tl, reuse ? reuse->slave : NULL, &c->log);
    return keep_state(c, reuse, loaded, &fields, FMUState);
}

/* ------------------------------------------------------ events and stepping */
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    ENTER(instance);
    return fmi3OK; /* providesEvaluateDiscreteStates="false": the standard says the call is ignored */
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    ENTER(instance);
    fmi3Boolean *flags[] = {discreteStatesNeedUpdate, terminateSimulation, nominalsOfContinuousStatesChanged,
                            valuesOfContinuousStatesChanged, nextEventTimeDefined};
    int null = !nextEventTime;
    for (size_t i = 0; i < sizeof flags / sizeof flags[0]; i++) {
        if (flags[i]) *flags[i] = fmi3False;
        else null = 1;
    }
    if (nextEventTime) *nextEventTime = 0.0;
    if (null) return refuse(c, "%s: an output argument is NULL", c->call);
    double values[N_UPDATE_FIELDS];
    int present[N_UPDATE_FIELDS];
    int ok = slave_call_fields(c->slave, &UPDATE_DISCRETE_STATES, 0, NULL, NULL, NULL, N_UPDATE_FIELDS, UPDATE_FIELDS,
                               values, present, &c->log);
    if (ok) {
        *discreteStatesNeedUpdate = present[UPDATE_AGAIN] && values[UPDATE_AGAIN] != 0.0;
        *terminateSimulation = present[UPDATE_TERMINATE] && values[UPDATE_TERMINATE] != 0.0;
        *nextEventTimeDefined = present[UPDATE_NEXT_DEFINED] && values[UPDATE_NEXT_DEFINED] != 0.0
                                && present[UPDATE_NEXT];
        if (*nextEventTimeDefined) *nextEventTime = values[UPDATE_NEXT];
    }
    return finish(c, ok);
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ENTER(instance);
    c->mode = S_STEP;
    c->set_in_step_mode = 0;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *found = as_instance(instance);
    /* the outputs are written whatever happens: on an error the FMU asks to terminate, at its own time */
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3True;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = found ? found->time : currentCommunicationPoint;
    ENTER(instance);
    c->set_in_step_mode = 0;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return refuse(c, "%s: an output argument is NULL", c->call);
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (!isfinite(t) || !isfinite(h) || h <= 0.0)
        return refuse(c, "%s: expected a finite currentCommunicationPoint and a finite communicationStepSize > 0, "
                      "got %.17g and %.17g", c->call, t, h);
    if (c->stop_defined && t + h > c->stop_time + STOP_TOLERANCE * fmax(1.0, fabs(c->stop_time)))
        return refuse(c, "%s: the step from %.17g s with h = %.17g s ends after the stopTime %.17g s of "
                      "fmi3EnterInitializationMode", c->call, t, h, c->stop_time);
    const double args[] = {t, h};
    double values[N_STEP_FIELDS];
    int present[N_STEP_FIELDS], accepted = 0;
    int ok = slave_call_fields(c->slave, &DO_STEP, 2, args, NULL, &accepted, N_STEP_FIELDS, STEP_FIELDS, values,
                               present, &c->log);
    if (ok && present[STEP_STATUS]) accepted = values[STEP_STATUS] <= (double)fmi3Warning;
    if (ok && !accepted)
        queue_error(c, "%s: the model refused the step from t = %.17g s with h = %.17g s", c->call, t, h);
    if (ok && accepted) {
        c->time = t + h;
        *lastSuccessfulTime = c->time;
        *eventHandlingNeeded = c->event_mode_used && present[STEP_EVENT] && values[STEP_EVENT] != 0.0;
        *terminateSimulation = present[STEP_TERMINATE] && values[STEP_TERMINATE] != 0.0;
    }
    return finish(c, ok && accepted);
}

/* ----------------------------------------------------------- not supported */
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    ENTER(instance);
    return refuse(c, "%s is not supported: the FMU has no structural parameters", c->call);
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    ENTER(instance);
    return refuse(c, "%s is not supported: the FMU has no structural parameters", c->call);
}

static fmi3Status no_clocks(Instance *c) { return refuse(c, "%s is not supported: the FMU has no clocks", c->call); }

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)valueReferences, (void)nValueReferences, (void)values;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)valueReferences, (void)nValueReferences, (void)values;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions, (void)qualifiers;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    ENTER(instance);
    return no_clocks(c);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    ENTER(instance);
    return refuse(c, "%s is not supported (providesPerElementDependencies=\"false\"): see ModelStructure", c->call);
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    ENTER(instance);
    return refuse(c, "%s is not supported (providesPerElementDependencies=\"false\"): see ModelStructure", c->call);
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    ENTER(instance);
    return refuse(c, "%s is not supported (providesDirectionalDerivatives=\"false\")", c->call);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    ENTER(instance);
    return refuse(c, "%s is not supported (providesAdjointDerivatives=\"false\")", c->call);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    ENTER(instance);
    return refuse(c, "%s is not supported (maxOutputDerivativeOrder=\"0\")", c->call);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    ENTER(instance);
    return refuse(c, "%s is for Scheduled Execution: this FMU is for Co-Simulation", c->call);
}

/* Model Exchange only. */
static fmi3Status model_exchange_only(Instance *c) {
    return refuse(c, "%s is for Model Exchange: this FMU is for Co-Simulation", c->call);
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates, (void)nContinuousStates;
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives, (void)nContinuousStates;
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators, (void)nEventIndicators;
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates, (void)nContinuousStates;
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals, (void)nContinuousStates;
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    ENTER(instance);
    return model_exchange_only(c);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    ENTER(instance);
    return model_exchange_only(c);
}
