/*
 * A native FMI 3.0 co-simulation host that ends the way ordinary programs do: by returning from
 * main, so that the C exit handlers and the loaded libraries' destructors all run.
 *
 *     fmi3_exit_host N_STEPS STEP DLCLOSE  LIBRARY TOKEN RESOURCE_PATH EVENT_MODE VR[,VR...]  [LIBRARY ...]
 *
 * Each group of five arguments is one FMU: its binary, instantiation token, resources folder,
 * whether to use Event Mode (1) or not (0), and the Float64 variables to read. The host loads
 * every FMU's library with dlopen, instantiates it, enters and exits Initialization Mode, then
 * takes N_STEPS steps of size STEP, FMU after FMU (with Event Mode: fmi3EnterEventMode after the
 * first step, fmi3UpdateDiscreteStates, fmi3EnterStepMode before each fmi3DoStep), reading the
 * variables after each step; then fmi3Terminate and fmi3FreeInstance for each, fmi3FreeInstance,
 * dlclose when DLCLOSE is 1, prints "done t=<time> <values of the last FMU>" and returns 0.
 * Status 2: usage, 3: loading, 4: an FMI call failed. The FMUs' log messages go to stderr with
 * their status and category.
 *
 * The FMI 3.0 types are the standard's header's (fmi3FunctionTypes.h, fmpy's copy).
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#define MAX_FMUS 16
#define MAX_VRS 64

static const char *STATUS[] = {"OK", "Warning", "Discard", "Error", "Fatal"};

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    fprintf(stderr, "[%s] %s: %s\n", (unsigned)status <= fmi3Fatal ? STATUS[status] : "?",
            category ? category : "(NULL)", message ? message : "(NULL)");
}

typedef struct {
    void *lib;
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3EnterEventModeTYPE *enter_event;
    fmi3UpdateDiscreteStatesTYPE *update;
    fmi3EnterStepModeTYPE *enter_step;
    fmi3DoStepTYPE *do_step;
    fmi3GetFloat64TYPE *get_float64;
    fmi3TerminateTYPE *terminate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3Instance instance;
    int event_mode;
    fmi3ValueReference vr[MAX_VRS];
    fmi3Float64 value[MAX_VRS];
    size_t n_vr;
} Fmu;

static void *resolve(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) fprintf(stderr, "fmi3_exit_host: %s not found: %s\n", name, dlerror());
    return f;
}

static int load(Fmu *f, const char *path) {
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "fmi3_exit_host: cannot load %s: %s\n", path, dlerror());
        return 0;
    }
    *(void **)&f->instantiate = resolve(f->lib, "fmi3InstantiateCoSimulation");
    *(void **)&f->enter_init = resolve(f->lib, "fmi3EnterInitializationMode");
    *(void **)&f->exit_init = resolve(f->lib, "fmi3ExitInitializationMode");
    *(void **)&f->enter_event = resolve(f->lib, "fmi3EnterEventMode");
    *(void **)&f->update = resolve(f->lib, "fmi3UpdateDiscreteStates");
    *(void **)&f->enter_step = resolve(f->lib, "fmi3EnterStepMode");
    *(void **)&f->do_step = resolve(f->lib, "fmi3DoStep");
    *(void **)&f->get_float64 = resolve(f->lib, "fmi3GetFloat64");
    *(void **)&f->terminate = resolve(f->lib, "fmi3Terminate");
    *(void **)&f->free_instance = resolve(f->lib, "fmi3FreeInstance");
    return f->instantiate && f->enter_init && f->exit_init && f->enter_event && f->update && f->enter_step
           && f->do_step && f->get_float64 && f->terminate && f->free_instance;
}

#define CHECK(call, what)                                                                    \
    do {                                                                                     \
        fmi3Status s_ = (call);                                                              \
        if (s_ > fmi3Warning) {                                                              \
            fprintf(stderr, "fmi3_exit_host: %s returned %s\n", what, STATUS[s_]);           \
            return 4;                                                                        \
        }                                                                                    \
    } while (0)

/* The Event Mode exchange of a sample: fmi3UpdateDiscreteStates until nothing is left, fmi3EnterStepMode. */
static int handle_events(Fmu *f) {
    fmi3Boolean again = fmi3True, terminate, nominals, values, defined;
    fmi3Float64 next;
    while (again) CHECK(f->update(f->instance, &again, &terminate, &nominals, &values, &defined, &next),
                        "fmi3UpdateDiscreteStates");
    CHECK(f->enter_step(f->instance), "fmi3EnterStepMode");
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 9 || (argc - 4) % 5 != 0 || (argc - 4) / 5 > MAX_FMUS) {
        fprintf(stderr, "usage: %s N_STEPS STEP DLCLOSE LIBRARY TOKEN RESOURCE_PATH EVENT_MODE VR[,VR...] ...\n",
                argv[0]);
        return 2;
    }
    long n_steps = strtol(argv[1], NULL, 10);
    double h = strtod(argv[2], NULL);
    int unload = strcmp(argv[3], "1") == 0;
    size_t n = (size_t)(argc - 4) / 5;
    static Fmu fmus[MAX_FMUS];
    for (size_t i = 0; i < n; i++) {
        Fmu *f = &fmus[i];
        char **a = argv + 4 + 5 * i;
        if (!load(f, a[0])) return 3;
        f->event_mode = strcmp(a[3], "1") == 0;
        for (char *item = strtok(a[4], ","); item && f->n_vr < MAX_VRS; item = strtok(NULL, ","))
            f->vr[f->n_vr++] = (fmi3ValueReference)strtoul(item, NULL, 10);
        char name[32];
        snprintf(name, sizeof name, "host%zu", i);
        f->instance = f->instantiate(name, a[1], a[2], fmi3False, fmi3False, f->event_mode ? fmi3True : fmi3False,
                                     fmi3False, NULL, 0, NULL, logger, NULL);
        if (!f->instance) {
            fprintf(stderr, "fmi3_exit_host: fmi3InstantiateCoSimulation failed for %s\n", a[0]);
            return 4;
        }
        CHECK(f->enter_init(f->instance, fmi3False, 0.0, 0.0, fmi3True, (double)n_steps * h),
              "fmi3EnterInitializationMode");
        CHECK(f->exit_init(f->instance), "fmi3ExitInitializationMode");
    }
    for (long k = 0; k < n_steps; k++) {
        for (size_t i = 0; i < n; i++) {
            Fmu *f = &fmus[i];
            if (f->event_mode) {
                if (k > 0) CHECK(f->enter_event(f->instance), "fmi3EnterEventMode");
                if (handle_events(f)) return 4;
            }
            fmi3Boolean event, terminate, early;
            fmi3Float64 last;
            CHECK(f->do_step(f->instance, (double)k * h, h, fmi3True, &event, &terminate, &early, &last), "fmi3DoStep");
            if (terminate || early) {
                fprintf(stderr, "fmi3_exit_host: fmi3DoStep asked to terminate or returned early\n");
                return 4;
            }
            CHECK(f->get_float64(f->instance, f->vr, f->n_vr, f->value, f->n_vr), "fmi3GetFloat64");
        }
    }
    for (size_t i = 0; i < n; i++) {
        CHECK(fmus[i].terminate(fmus[i].instance), "fmi3Terminate");
        fmus[i].free_instance(fmus[i].instance);
    }
    for (size_t i = 0; unload && i < n; i++)
        if (dlclose(fmus[i].lib) != 0) {
            fprintf(stderr, "fmi3_exit_host: dlclose failed: %s\n", dlerror());
            return 3;
        }
    printf("done t=%.17g", (double)n_steps * h);
    for (size_t i = 0; i < fmus[n - 1].n_vr; i++) printf(" %.17g", fmus[n - 1].value[i]);
    printf("\n");
    return 0;
}
