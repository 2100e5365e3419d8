/*
 * A native FMI 2.0 co-simulation host that ends the way ordinary programs do: by returning
 * from main, so that the C exit handlers and the loaded libraries' destructors all run.
 *
 *     normal_exit_host LIBRARY GUID RESOURCE_URI N_STEPS STEP VR[,VR...] [dlclose]
 *
 * It loads LIBRARY with dlopen, instantiates the FMU, calls fmi2SetupExperiment,
 * fmi2EnterInitializationMode and fmi2ExitInitializationMode, takes N_STEPS steps of size
 * STEP reading the Real variables VR after each, calls fmi2Terminate and fmi2FreeInstance,
 * unloads the library when the last argument is "dlclose", prints "done t=<time> <values>"
 * and returns 0. Status 2: usage, 3: loading, 4: an FMI call failed. The FMU's log messages
 * go to stderr with their status and category ("(NULL)" for a NULL category).
 *
 * The FMI 2.0 types are declared in fmi2_host.h from the standard's C API.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_host.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    char text[4096];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    fprintf(stderr, "[%s] %s %s: %s\n", (unsigned)status <= fmi2Pending ? STATUS[status] : "?",
            instance ? instance : "(NULL)", category ? category : "(NULL)", text);
}

static void *resolve(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) fprintf(stderr, "normal_exit_host: %s not found: %s\n", name, dlerror());
    return f;
}

#define CHECK(call, what)                                                                    \
    do {                                                                                     \
        fmi2Status s_ = (call);                                                              \
        if (s_ > fmi2Warning) {                                                              \
            fprintf(stderr, "normal_exit_host: %s returned %s\n", what, STATUS[s_]);       \
            return 4;                                                                        \
        }                                                                                    \
    } while (0)

int main(int argc, char **argv) {
    if (argc != 7 && argc != 8) {
        fprintf(stderr, "usage: %s LIBRARY GUID RESOURCE_URI N_STEPS STEP VR[,VR...] [dlclose]\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "normal_exit_host: cannot load %s: %s\n", argv[1], dlerror());
        return 3;
    }
    Instantiate instantiate = (Instantiate)resolve(lib, "fmi2Instantiate");
    SetupExperiment setup = (SetupExperiment)resolve(lib, "fmi2SetupExperiment");
    ComponentOnly enter_init = (ComponentOnly)resolve(lib, "fmi2EnterInitializationMode");
    ComponentOnly exit_init = (ComponentOnly)resolve(lib, "fmi2ExitInitializationMode");
    ComponentOnly terminate = (ComponentOnly)resolve(lib, "fmi2Terminate");
    SetGetReal get_real = (SetGetReal)resolve(lib, "fmi2GetReal");
    DoStep do_step = (DoStep)resolve(lib, "fmi2DoStep");
    FreeInstance free_instance = (FreeInstance)resolve(lib, "fmi2FreeInstance");
    if (!instantiate || !setup || !enter_init || !exit_init || !terminate || !get_real || !do_step || !free_instance)
        return 3;

    long n_steps = strtol(argv[4], NULL, 10);
    double h = strtod(argv[5], NULL);
    fmi2ValueReference vr[64];
    fmi2Real value[64];
    size_t n_vr = 0;
    for (char *item = strtok(argv[6], ","); item && n_vr < 64; item = strtok(NULL, ","))
        vr[n_vr++] = (fmi2ValueReference)strtoul(item, NULL, 10);

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("host", fmi2CoSimulation, argv[2], argv[3], &callbacks, 0, 0);
    if (!c) {
        fprintf(stderr, "normal_exit_host: fmi2Instantiate failed\n");
        return 4;
    }
    CHECK(setup(c, 0, 0.0, 0.0, 1, (double)n_steps * h), "fmi2SetupExperiment");
    CHECK(enter_init(c), "fmi2EnterInitializationMode");
    CHECK(exit_init(c), "fmi2ExitInitializationMode");
    double t = 0.0;
    for (long k = 0; k < n_steps; k++) {
        t = (double)k * h;
        CHECK(do_step(c, t, h, 1), "fmi2DoStep");
        CHECK(get_real(c, vr, n_vr, value), "fmi2GetReal");
    }
    CHECK(terminate(c), "fmi2Terminate");
    free_instance(c);
    if (argc == 8 && strcmp(argv[7], "dlclose") == 0 && dlclose(lib) != 0) {
        fprintf(stderr, "normal_exit_host: dlclose failed: %s\n", dlerror());
        return 3;
    }
    printf("done t=%.17g", (double)n_steps * h);
    for (size_t i = 0; i < n_vr; i++) printf(" %.17g", value[i]);
    printf("\n");
    return 0;
}
