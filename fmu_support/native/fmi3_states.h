/*
 * fmi3_states.h: the FMI 3.0 co-simulation states of an instance, and the states each FMI call
 * is allowed in (fmi3_abi.c enters every call through this table), from the standard's state
 * machine (sections 2.3 and 4.2 of FMI 3.0).
 */
#ifndef CABLE_COSIM_FMI3_STATES_H
#define CABLE_COSIM_FMI3_STATES_H

#include "abi_support.h"

typedef enum {
    S_INSTANTIATED = 1u << 0,
    S_CONFIGURATION = 1u << 1, /* never entered: the FMUs have no structural parameters */
    S_INIT = 1u << 2,          /* Initialization Mode */
    S_EVENT = 1u << 3,         /* Event Mode (only with eventModeUsed) */
    S_STEP = 1u << 4,          /* Step Mode */
    S_TERMINATED = 1u << 5,    /* after fmi3Terminate, and after any call that returned fmi3Error */
} State3;

#define S_ANY (S_INSTANTIATED | S_CONFIGURATION | S_INIT | S_EVENT | S_STEP | S_TERMINATED)
#define S_GET (S_INSTANTIATED | S_INIT | S_EVENT | S_STEP | S_TERMINATED) /* start values in Instantiated */
#define S_SET (S_INSTANTIATED | S_INIT | S_EVENT | S_STEP)
#define N_STATES3 6

/* The states' names in messages, by bit. */
static const char *const STATE3_NAMES[N_STATES3] = {"Instantiated", "Configuration Mode", "Initialization Mode",
                                                     "Event Mode", "Step Mode", "Terminated"};

/* Every FMI 3.0 function that takes an fmi3Instance. A call in a state outside its set is refused
 * (fmi3Error, logged; the instance is then Terminated, as the standard's state machine says).
 * The functions this library does not support are allowed everywhere and then refuse every call
 * with their own message. */
static const StateRule STATE3_TABLE[] = {
    {"fmi3SetDebugLogging", S_ANY},
    {"fmi3FreeInstance", S_ANY},
    {"fmi3EnterInitializationMode", S_INSTANTIATED},
    {"fmi3ExitInitializationMode", S_INIT},
    {"fmi3EnterEventMode", S_STEP}, /* with eventModeUsed */
    {"fmi3Terminate", S_EVENT | S_STEP},
    {"fmi3Reset", S_ANY},
    {"fmi3GetFloat32", S_GET},
    {"fmi3GetFloat64", S_GET},
    {"fmi3GetInt8", S_GET},
    {"fmi3GetUInt8", S_GET},
    {"fmi3GetInt16", S_GET},
    {"fmi3GetUInt16", S_GET},
    {"fmi3GetInt32", S_GET},
    {"fmi3GetUInt32", S_GET},
    {"fmi3GetInt64", S_GET},
    {"fmi3GetUInt64", S_GET},
    {"fmi3GetBoolean", S_GET},
    {"fmi3GetString", S_GET},
    {"fmi3GetBinary", S_GET},
    {"fmi3SetFloat32", S_SET},
    {"fmi3SetFloat64", S_SET},
    {"fmi3SetInt8", S_SET},
    {"fmi3SetUInt8", S_SET},
    {"fmi3SetInt16", S_SET},
    {"fmi3SetUInt16", S_SET},
    {"fmi3SetInt32", S_SET},
    {"fmi3SetUInt32", S_SET},
    {"fmi3SetInt64", S_SET},
    {"fmi3SetUInt64", S_SET},
    {"fmi3SetBoolean", S_SET},
    {"fmi3SetString", S_SET},
    {"fmi3SetBinary", S_SET},
    {"fmi3GetFMUState", S_ANY}, /* the FMU state functions: when canGetAndSetFMUState="true" */
    {"fmi3SetFMUState", S_ANY},
    {"fmi3FreeFMUState", S_ANY},
    {"fmi3SerializedFMUStateSize", S_ANY}, /* and canSerializeFMUState="true" */
    {"fmi3SerializeFMUState", S_ANY},
    {"fmi3DeserializeFMUState", S_ANY},
    {"fmi3EnterConfigurationMode", S_ANY}, /* not supported: no structural parameters */
    {"fmi3ExitConfigurationMode", S_CONFIGURATION},
    {"fmi3EvaluateDiscreteStates", S_EVENT}, /* providesEvaluateDiscreteStates="false": ignored */
    {"fmi3UpdateDiscreteStates", S_EVENT},
    {"fmi3EnterStepMode", S_EVENT},
    {"fmi3DoStep", S_STEP},
    {"fmi3GetClock", S_ANY}, /* not supported: no clocks */
    {"fmi3SetClock", S_ANY},
    {"fmi3GetIntervalDecimal", S_ANY},
    {"fmi3GetIntervalFraction", S_ANY},
    {"fmi3GetShiftDecimal", S_ANY},
    {"fmi3GetShiftFraction", S_ANY},
    {"fmi3SetIntervalDecimal", S_ANY},
    {"fmi3SetIntervalFraction", S_ANY},
    {"fmi3SetShiftDecimal", S_ANY},
    {"fmi3SetShiftFraction", S_ANY},
    {"fmi3GetNumberOfVariableDependencies", S_ANY}, /* not supported: providesPerElementDependencies="false" */
    {"fmi3GetVariableDependencies", S_ANY},
    {"fmi3GetDirectionalDerivative", S_ANY}, /* not supported: providesDirectionalDerivatives="false" */
    {"fmi3GetAdjointDerivative", S_ANY},     /* not supported: providesAdjointDerivatives="false" */
    {"fmi3GetOutputDerivatives", S_ANY},     /* not supported: maxOutputDerivativeOrder="0" */
    {"fmi3ActivateModelPartition", S_ANY},   /* Scheduled Execution only */
    {"fmi3EnterContinuousTimeMode", S_ANY},  /* Model Exchange only, as all below */
    {"fmi3CompletedIntegratorStep", S_ANY},
    {"fmi3SetTime", S_ANY},
    {"fmi3SetContinuousStates", S_ANY},
    {"fmi3GetContinuousStateDerivatives", S_ANY},
    {"fmi3GetEventIndicators", S_ANY},
    {"fmi3GetContinuousStates", S_ANY},
    {"fmi3GetNominalsOfContinuousStates", S_ANY},
    {"fmi3GetNumberOfEventIndicators", S_ANY},
    {"fmi3GetNumberOfContinuousStates", S_ANY},
};

#endif
