/*
 * A minimal native (non-Python) FMI 2.0 co-simulation host, for the test suite.
 *
 * It loads an FMU's shared library with dlopen, resolves the FMI 2.0 functions with
 * dlsym, instantiates the FMU, sets a constant input, steps it with a fixed step and
 * prints the requested outputs after every step:
 *
 *     native_host LIBRARY GUID RESOURCE_URI N_STEPS STEP VR_IN=VALUE[,VR_IN=VALUE...] VR_OUT[,VR_OUT...]
 *
 * Output: one line per communication point, "k t y1 y2 ..." with 17 significant digits
 * (row 0 is the state after initialization). The communication points are t_k = k * STEP,
 * as cable-cosim's master computes them. Exit status 0 on success, 2 usage, 3 loading,
 * 4 an FMI call failed; the FMU's log messages go to stderr with their status and category.
 *
 * The process ends with _exit() after flushing: PythonFMU 0.7.0's binary releases its
 * interpreter state twice in the C exit handlers (see master/fmi.py, hard_exit), which
 * makes glibc abort now and then in any process that loaded it.
 *
 * The FMI 2.0 types are declared in fmi2_host.h from the FMI 2.0 standard's C API: a host
 * only needs the calling conventions of the functions it calls.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2_host.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    char text[4096];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    fprintf(stderr, "[%s] %s %s: %s\n", status <= fmi2Pending ? STATUS[status] : "?", instance ? instance : "",
            category ? category : "(no category)", text);
}

static void *resolve(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "native_host: %s not found: %s\n", name, dlerror());
        fflush(stderr);
        _exit(3);
    }
    return f;
}

static int parse_list(char *text, fmi2ValueReference *vr, fmi2Real *value, int max) {
    int n = 0;
    for (char *item = strtok(text, ","); item && n < max; item = strtok(NULL, ",")) {
        char *eq = strchr(item, '=');
        vr[n] = (fmi2ValueReference)strtoul(item, NULL, 10);
        if (value) value[n] = eq ? strtod(eq + 1, NULL) : 0.0;
        n++;
    }
    return n;
}

static int finish(int code) {
    fflush(stdout);
    fflush(stderr);
    _exit(code);
}

#define CHECK(call, what)                                                          \
    do {                                                                           \
        fmi2Status s_ = (call);                                                    \
        if (s_ > fmi2Warning) {                                                    \
            fprintf(stderr, "native_host: %s returned %s\n", what, STATUS[s_]);   \
            return finish(4);                                                      \
        }                                                                          \
    } while (0)

int main(int argc, char **argv) {
    if (argc != 8) {
        fprintf(stderr, "usage: %s LIBRARY GUID RESOURCE_URI N_STEPS STEP VR=VALUE[,...] VR[,...]\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "native_host: cannot load %s: %s\n", argv[1], dlerror());
        return finish(3);
    }
    Instantiate instantiate = (Instantiate)resolve(lib, "fmi2Instantiate");
    SetupExperiment setup = (SetupExperiment)resolve(lib, "fmi2SetupExperiment");
    ComponentOnly enter_init = (ComponentOnly)resolve(lib, "fmi2EnterInitializationMode");
    ComponentOnly exit_init = (ComponentOnly)resolve(lib, "fmi2ExitInitializationMode");
    ComponentOnly terminate = (ComponentOnly)resolve(lib, "fmi2Terminate");
    SetGetReal set_real = (SetGetReal)resolve(lib, "fmi2SetReal");
    SetGetReal get_real = (SetGetReal)resolve(lib, "fmi2GetReal");
    DoStep do_step = (DoStep)resolve(lib, "fmi2DoStep");
    FreeInstance free_instance = (FreeInstance)resolve(lib, "fmi2FreeInstance");

    long n_steps = strtol(argv[4], NULL, 10);
    double h = strtod(argv[5], NULL);
    fmi2ValueReference in_vr[64], out_vr[64];
    fmi2Real in_value[64], out_value[64];
    int n_in = parse_list(argv[6], in_vr, in_value, 64);
    int n_out = parse_list(argv[7], out_vr, NULL, 64);

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("native", fmi2CoSimulation, argv[2], argv[3], &callbacks, 0, 1);
    if (!c) {
        fprintf(stderr, "native_host: fmi2Instantiate failed\n");
        return finish(4);
    }
    CHECK(setup(c, 0, 0.0, 0.0, 1, n_steps * h), "fmi2SetupExperiment");
    CHECK(enter_init(c), "fmi2EnterInitializationMode");
    CHECK(set_real(c, in_vr, (size_t)n_in, in_value), "fmi2SetReal");
    CHECK(exit_init(c), "fmi2ExitInitializationMode");
    for (long k = 0; k <= n_steps; k++) {
        double t = (double)k * h;
        CHECK(get_real(c, out_vr, (size_t)n_out, out_value), "fmi2GetReal");
        printf("%ld %.17g", k, t);
        for (int i = 0; i < n_out; i++) printf(" %.17g", out_value[i]);
        printf("\n");
        if (k == n_steps) break;
        CHECK(do_step(c, t, h, 1), "fmi2DoStep");
    }
    CHECK(terminate(c), "fmi2Terminate");
    free_instance(c);
    return finish(0); /* no dlclose, no C exit handlers: see the comment at the top */
}
