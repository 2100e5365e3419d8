/*
 * fmu_resources.h: what the library reads from an FMU's resources folder at instantiation.
 *
 * - cable_cosim_fmu.txt, written by cable-cosim build from the final modelDescription.xml:
 *   "key=value" lines (UTF-8, '\n' or "\r\n"; blank lines and lines starting with '#' are
 *   skipped, unknown keys ignored) with exactly one of each key the ABI layer names in its
 *   ResourceKeys; FMI 2.0:
 *       guid=<the modelDescription's guid>
 *       modelIdentifier=<CoSimulation's modelIdentifier>
 *       canGetAndSetFMUstate=true|false
 *       canSerializeFMUstate=true|false
 *   FMI 3.0: instantiationToken, modelIdentifier, canGetAndSetFMUState, canSerializeFMUState
 *   and hasEventMode (true|false);
 * - slavemodule.txt, written by PythonFMU: its first word names the slave's Python module.
 */
#ifndef CABLE_COSIM_FMU_RESOURCES_H
#define CABLE_COSIM_FMU_RESOURCES_H

#include <stddef.h>

#define FMU_RESOURCE_FILE "cable_cosim_fmu.txt"

/* The keys of one FMI version's resource file; NULL: the version has no such key (the flag stays 0). */
typedef struct {
    const char *token;            /* "guid", "instantiationToken" */
    const char *can_state;        /* "canGetAndSetFMUstate", "canGetAndSetFMUState" */
    const char *can_serialize;    /* "canSerializeFMUstate", "canSerializeFMUState" */
    const char *has_event_mode;   /* NULL, "hasEventMode" */
} ResourceKeys;

typedef struct {
    char *token; /* the GUID (FMI 2.0) or instantiation token (FMI 3.0) */
    char *model_identifier;
    int can_get_and_set_state;
    int can_serialize_state; /* only with can_get_and_set_state */
    int has_event_mode;
    char *slave_module;
} FmuResources;

/* Read both files of the folder into *out: 1, or 0 with a one-line reason in error[size]
 * (nothing to free then). */
int fmu_resources_read(const char *folder, const ResourceKeys *keys, FmuResources *out, char *error, size_t size);

void fmu_resources_free(FmuResources *r);

#endif
