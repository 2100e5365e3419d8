/*
 * fmi2_states.h: the FMI 2.0 co-simulation states of an instance, and the states each FMI
 * call is allowed in (fmi2_abi.c enters every call through this table).
 */
#ifndef CABLE_COSIM_FMI2_STATES_H
#define CABLE_COSIM_FMI2_STATES_H

#include "abi_support.h"

typedef enum {
    M_INSTANTIATED = 1u << 0,
    M_INIT = 1u << 1, /* initialization mode */
    M_STEP = 1u << 2, /* stepComplete: the only step-mode state (fmi2DoStep is synchronous, never Discard) */
    M_TERMINATED = 1u << 3,
    M_ERROR = 1u << 4, /* after a model error; left by fmi2SetFMUstate, fmi2Reset or fmi2FreeInstance */
} Mode;

#define M_ANY (M_INSTANTIATED | M_INIT | M_STEP | M_TERMINATED | M_ERROR)
#define N_MODES 5

/* The states' names in messages, by bit. */
static const char *const MODE_NAMES[N_MODES] = {"instantiated", "initialization mode", "step mode", "terminated",
                                                "error"};
#define M_GET (M_INIT | M_STEP | M_TERMINATED | M_ERROR) /* in the error state for diagnostics */
#define M_SET (M_INSTANTIATED | M_INIT | M_STEP)

/* Every FMI function that takes an fmi2Component. A call in a state outside its set is refused
 * (fmi2Error, logged, the instance unchanged). The functions this library does not support are
 * allowed everywhere and then refuse every call with their own message. */
static const StateRule STATE_TABLE[] = {
    {"fmi2SetDebugLogging", M_ANY},
    {"fmi2FreeInstance", M_ANY},
    {"fmi2SetupExperiment", M_INSTANTIATED},
    {"fmi2EnterInitializationMode", M_INSTANTIATED}, /* after fmi2SetupExperiment */
    {"fmi2ExitInitializationMode", M_INIT},
    {"fmi2Terminate", M_STEP | M_ERROR},
    {"fmi2Reset", M_ANY},
    {"fmi2GetReal", M_GET},
    {"fmi2GetInteger", M_GET},
    {"fmi2GetBoolean", M_GET},
    {"fmi2GetString", M_GET},
    {"fmi2SetReal", M_SET},
    {"fmi2SetInteger", M_SET},
    {"fmi2SetBoolean", M_SET},
    {"fmi2SetString", M_SET},
    {"fmi2GetFMUstate", M_ANY}, /* the FMU state functions: when canGetAndSetFMUstate="true" */
    {"fmi2SetFMUstate", M_ANY},
    {"fmi2FreeFMUstate", M_ANY},
    {"fmi2SerializedFMUstateSize", M_ANY}, /* and canSerializeFMUstate="true" */
    {"fmi2SerializeFMUstate", M_ANY},
    {"fmi2DeSerializeFMUstate", M_ANY},
    {"fmi2GetDirectionalDerivative", M_ANY}, /* not supported */
    {"fmi2SetRealInputDerivatives", M_ANY},  /* not supported */
    {"fmi2GetRealOutputDerivatives", M_ANY}, /* not supported */
    {"fmi2DoStep", M_STEP},
    {"fmi2CancelStep", M_ANY}, /* not supported */
    {"fmi2GetStatus", M_STEP},
    {"fmi2GetRealStatus", M_STEP},
    {"fmi2GetIntegerStatus", M_STEP},
    {"fmi2GetBooleanStatus", M_STEP},
    {"fmi2GetStringStatus", M_STEP},
};

#endif
