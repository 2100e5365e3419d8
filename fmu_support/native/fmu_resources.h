/*
 * fmu_resources.h: what the library reads from an FMU's resources folder at instantiation.
 *
 * - cable_cosim_fmu.txt, written by cable-cosim build from the final modelDescription.xml:
 *   "key=value" lines (UTF-8, '\n' or "\r\n"; blank lines and lines starting with '#' are
 *   skipped, unknown keys ignored) with exactly one of each
 *       guid=<the modelDescription's guid>
 *       modelIdentifier=<CoSimulation's modelIdentifier>
 *       canGetAndSetFMUstate=true|false
 *       canSerializeFMUstate=true|false
 * - slavemodule.txt, written by PythonFMU: its first word names the slave's Python module.
 */
#ifndef CABLE_COSIM_FMU_RESOURCES_H
#define CABLE_COSIM_FMU_RESOURCES_H

#include <stddef.h>

#define FMU_RESOURCE_FILE "cable_cosim_fmu.txt"

typedef struct {
    char *guid;
    char *model_identifier;
    int can_get_and_set_state;
    int can_serialize_state; /* only with can_get_and_set_state */
    char *slave_module;
} FmuResources;

/* Read both files of the folder into *out: 1, or 0 with a one-line reason in error[size]
 * (nothing to free then). */
int fmu_resources_read(const char *folder, FmuResources *out, char *error, size_t size);

void fmu_resources_free(FmuResources *r);

#endif
