/*
 * cable_cosim_fmi2.c: an FMI 2.0 co-simulation export library for PythonFMU slaves.
 *
 * One copy of this library is the binaries/linux64/<modelIdentifier>.so of an FMU whose
 * resources/ folder holds a PythonFMU model: resources/slavemodule.txt names a Python
 * module, and that module defines a subclass of pythonfmu.Fmi2Slave. Every FMI call is
 * forwarded to the slave object (setup_experiment, do_step, get_real, ...), the slave's
 * log queue is forwarded to the host's logger, and the FMI 2.0 co-simulation state
 * machine is kept here. fmu_support/native/README.md describes the behaviour (status
 * rules, states, recovery, FMU state format).
 *
 * Python runtime: the library is not linked against libpython; it uses the interpreter
 * the host has loaded (a Python host, or a native host that preloads libpython). If that
 * interpreter is not initialized, the first fmi2Instantiate initializes it and releases
 * the GIL. The interpreter is never finalized and the library has no destructor, atexit
 * handler or static object with a destructor: nothing of it runs at process exit.
 *
 * Every entry point that runs Python takes the GIL once (PyGILState_Ensure) and releases
 * it once; Python exceptions are caught, logged with category "logStatusError" and
 * cleared. Log messages are collected while the GIL is held and passed to the host's
 * logger after it is released.
 *
 * Build: gcc -shared -fPIC -O2 -std=c11 -Wall -Wextra -Werror -fvisibility=hidden
 *        -I<Python include> -I<fmpy/c-code> cable_cosim_fmi2.c -o <id>.so
 * (master/native.py does this). The FMI 2.0 types and prototypes come from the
 * standard's headers (fmi2Functions.h), which fmpy ships.
 */
#define _POSIX_C_SOURCE 200809L
#define PY_SSIZE_T_CLEAN
#ifndef Py_LIMITED_API
#define Py_LIMITED_API 0x030A0000 /* the stable ABI: one binary for every Python >= 3.10 */
#endif
#include <Python.h>

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fmi2Functions.h"

#define INSTANCE_MAGIC 0x43434649u /* "CCFI" */
#define STATE_MAGIC 0x43435354u    /* "CCST" */
#define SERIAL_MAGIC "CCFMI2ST"
#define SERIAL_VERSION 1u
#define TRACEBACK_LINES 8

/* ------------------------------------------------------------------ states */
typedef enum {
    M_INSTANTIATED = 1u << 0,
    M_INIT = 1u << 1,
    M_STEP = 1u << 2, /* stepComplete: the only step-mode state (doStep is synchronous, never Discard) */
    M_TERMINATED = 1u << 3,
    M_ERROR = 1u << 4,
} Mode;

#define M_ANY (M_INSTANTIATED | M_INIT | M_STEP | M_TERMINATED | M_ERROR)

static const char *mode_name(unsigned m) {
    switch (m) {
    case M_INSTANTIATED: return "instantiated";
    case M_INIT: return "initialization mode";
    case M_STEP: return "step mode";
    case M_TERMINATED: return "terminated";
    case M_ERROR: return "error";
    default: return "?";
    }
}

typedef struct {
    fmi2Status status;
    char *category;
    char *message; /* '%' already escaped as "%%": the logger's message is a printf format */
} LogEntry;

/* The value references of the last get (or set) call, and the Python tuple made of them. */
typedef struct {
    fmi2ValueReference *vr;
    size_t n;
    PyObject *tuple;
} VrCache;

typedef struct {
    uint32_t magic;
    char *name;
    char *resources; /* decoded path of the resources folder, no trailing '/' */
    char *module;    /* from resources/slavemodule.txt */
    char *guid;      /* from modelDescription.xml, NULL if that file is absent */
    int can_state, can_serialize;
    fmi2CallbackFunctions cb;
    int logging_on, visible;
    char **categories;
    size_t n_categories;
    unsigned mode;
    int setup_done;
    double time; /* last successful communication point */
    PyObject *cls, *inst;
    char *strings; /* storage of the last fmi2GetString result */
    LogEntry *log;
    size_t n_log, cap_log;
    VrCache get_vrs, set_vrs;
} Instance;

typedef struct {
    uint32_t magic;
    PyObject *py;    /* the slave's _get_fmu_state() */
    PyObject *bytes; /* _fmu_state_to_bytes(py), computed on first serialization */
    unsigned mode;
    int setup_done;
    double time;
} State;

/* ----------------------------------------------------------------- logging */
static char *dup_escaped(const char *s) {
    size_t n = 0;
    for (const char *p = s; *p; p++) n += (*p == '%') ? 2 : 1;
    char *out = malloc(n + 1);
    if (!out) return NULL;
    char *q = out;
    for (const char *p = s; *p; p++) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    return out;
}

static const char *default_category(fmi2Status s) {
    switch (s) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

/* Queue a message; it reaches the host's logger at the end of the call (flush_log). */
static void queue_log(Instance *c, fmi2Status status, const char *category, const char *message) {
    if (c->n_log == c->cap_log) {
        size_t cap = c->cap_log ? 2 * c->cap_log : 8;
        LogEntry *grown = realloc(c->log, cap * sizeof *grown);
        if (!grown) return;
        c->log = grown;
        c->cap_log = cap;
    }
    LogEntry *e = &c->log[c->n_log];
    e->status = status;
    e->category = strdup(category && *category ? category : default_category(status));
    e->message = dup_escaped(message ? message : "");
    if (!e->category || !e->message) {
        free(e->category);
        free(e->message);
        return;
    }
    c->n_log++;
}

static void queue_logf(Instance *c, fmi2Status status, const char *fmt, ...) {
    char text[2048];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    queue_log(c, status, default_category(status), text);
}

static int category_enabled(const Instance *c, const LogEntry *e) {
    if (e->status >= fmi2Error) return 1; /* errors always reach the host */
    if (!c->logging_on) return 0;
    if (c->n_categories == 0) return 1;
    for (size_t i = 0; i < c->n_categories; i++)
        if (strcmp(c->categories[i], e->category) == 0) return 1;
    return 0;
}

/* Pass the queued messages to the host's logger (without the GIL) and empty the queue. */
static void flush_log(Instance *c) {
    LogEntry *log = c->log; /* detached first: a logger that calls into this FMU queues into a new list */
    size_t n = c->n_log;
    c->log = NULL;
    c->n_log = c->cap_log = 0;
    for (size_t i = 0; i < n; i++) {
        LogEntry *e = &log[i];
        if (c->cb.logger && category_enabled(c, e))
            c->cb.logger(c->cb.componentEnvironment, c->name, e->status, e->category, e->message);
        free(e->category);
        free(e->message);
    }
    free(log);
}

/* A message before an instance exists (fmi2Instantiate failures). */
static void log_early(const fmi2CallbackFunctions *cb, fmi2String name, const char *fmt, ...) {
    if (!cb || !cb->logger) return;
    char text[2048];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    char *escaped = dup_escaped(text);
    if (!escaped) return;
    cb->logger(cb->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", escaped);
    free(escaped);
}

/* ------------------------------------------------------------ Python runtime */
static pthread_once_t py_once = PTHREAD_ONCE_INIT;

static void py_start(void) {
    if (Py_IsInitialized()) return;
    Py_InitializeEx(0); /* no signal handlers: the host owns them */
    PyEval_SaveThread(); /* release the GIL; every call takes it with PyGILState_Ensure */
}

/* Interned attribute names, created once (under the GIL) and kept for the process. */
static PyObject *n_setup, *n_enter, *n_exit, *n_step, *n_terminate, *n_get_real, *n_get_integer, *n_get_boolean,
    *n_get_string, *n_set_real, *n_set_integer, *n_set_boolean, *n_set_string, *n_get_state, *n_set_state,
    *n_to_bytes, *n_from_bytes, *n_queue, *n_msg, *n_category, *n_status;

static int names_ready(void) {
    if (n_status) return 1;
    struct {
        PyObject **slot;
        const char *text;
    } names[] = {
        {&n_setup, "setup_experiment"}, {&n_enter, "enter_initialization_mode"},
        {&n_exit, "exit_initialization_mode"}, {&n_step, "do_step"}, {&n_terminate, "terminate"},
        {&n_get_real, "get_real"}, {&n_get_integer, "get_integer"}, {&n_get_boolean, "get_boolean"},
        {&n_get_string, "get_string"}, {&n_set_real, "set_real"}, {&n_set_integer, "set_integer"},
        {&n_set_boolean, "set_boolean"}, {&n_set_string, "set_string"}, {&n_get_state, "_get_fmu_state"},
        {&n_set_state, "_set_fmu_state"}, {&n_to_bytes, "_fmu_state_to_bytes"},
        {&n_from_bytes, "_fmu_state_from_bytes"}, {&n_queue, "_get_log_queue"}, {&n_msg, "msg"},
        {&n_category, "category"}, {&n_status, "status"},
    };
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        if (*names[i].slot) continue;
        *names[i].slot = PyUnicode_InternFromString(names[i].text);
        if (!*names[i].slot) return 0;
    }
    return 1;
}

/* UTF-8 text of str(obj), or NULL (no exception left set). */
static char *str_of(PyObject *obj) {
    if (!obj) {
        PyErr_Clear(); /* the failed call that produced no object */
        return NULL;
    }
    PyObject *s = PyObject_Str(obj);
    char *out = NULL;
    if (s) {
        Py_ssize_t n;
        const char *u = PyUnicode_AsUTF8AndSize(s, &n);
        if (u) out = strdup(u);
        Py_DECREF(s);
    }
    PyErr_Clear();
    return out;
}

/* A list with the items of seq (a new reference; the same object if seq is a list), or NULL. */
static PyObject *as_list(PyObject *seq) {
    if (PyList_Check(seq)) return Py_NewRef(seq);
    return PySequence_List(seq);
}

/* Move the slave's log queue into the C queue. Needs the GIL; leaves no exception set. */
static void drain(Instance *c) {
    if (!c->inst) return;
    PyObject *q = PyObject_CallMethodObjArgs(c->inst, n_queue, NULL);
    if (!q) {
        PyErr_Clear();
        return;
    }
    PyObject *items = as_list(q);
    if (!items) {
        PyErr_Clear();
        Py_DECREF(q);
        return;
    }
    Py_ssize_t n = PyList_Size(items);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyList_GetItem(items, i);
        fmi2Status status = fmi2OK;
        PyObject *st = PyObject_GetAttr(item, n_status);
        if (st) {
            long v = PyLong_AsLong(st);
            if (v >= fmi2OK && v <= fmi2Fatal) status = (fmi2Status)v;
            Py_DECREF(st);
        }
        PyErr_Clear();
        char *category = NULL;
        PyObject *cat = PyObject_GetAttr(item, n_category);
        if (cat && PyUnicode_Check(cat)) category = str_of(cat);
        Py_XDECREF(cat);
        PyErr_Clear();
        PyObject *msg = PyObject_GetAttr(item, n_msg);
        char *text = str_of(msg);
        Py_XDECREF(msg);
        PyErr_Clear();
        queue_log(c, status, category, text ? text : "(the message could not be converted to text)");
        free(category);
        free(text);
    }
    Py_DECREF(items);
    if (n > 0) {
        if (PyList_Check(q)) PyList_SetSlice(q, 0, n, NULL);
        else Py_XDECREF(PyObject_CallMethod(q, "clear", NULL));
    }
    PyErr_Clear();
    Py_DECREF(q);
}

/* Append the last lines of text to buf. */
static void append_tail(char *buf, size_t size, const char *text, int lines) {
    const char *start = text + strlen(text);
    while (start > text && (start[-1] == '\n')) start--;
    const char *end = start;
    int seen = 0;
    while (start > text) {
        if (start[-1] == '\n' && ++seen == lines) break;
        start--;
    }
    size_t len = strlen(buf);
    snprintf(buf + len, size - len, "\n%.*s", (int)(end - start), start);
}

/* The pending Python exception becomes an error message (type, message, last traceback lines);
 * the slave's queued messages go first. Needs the GIL; clears the exception. */
static void report_exception(Instance *c, const char *where) {
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    if (value && tb) PyException_SetTraceback(value, tb);
    drain(c);
    char text[4096];
    PyObject *tn = type ? PyObject_GetAttrString(type, "__name__") : NULL;
    char *tname = str_of(tn);
    Py_XDECREF(tn);
    char *msg = str_of(value);
    snprintf(text, sizeof text, "%s: %s raised %s: %s", c->name, where, tname ? tname : "an exception",
             msg ? msg : "");
    free(tname);
    free(msg);
    if (tb) {
        PyObject *mod = PyImport_ImportModule("traceback");
        PyObject *lines = mod ? PyObject_CallMethod(mod, "format_exception", "OOO", type, value, tb) : NULL;
        PyObject *sep = lines ? PyUnicode_FromString("") : NULL;
        PyObject *joined = sep ? PyUnicode_Join(sep, lines) : NULL;
        Py_ssize_t n;
        const char *u = joined ? PyUnicode_AsUTF8AndSize(joined, &n) : NULL;
        if (u) append_tail(text, sizeof text, u, TRACEBACK_LINES);
        Py_XDECREF(joined);
        Py_XDECREF(sep);
        Py_XDECREF(lines);
        Py_XDECREF(mod);
        PyErr_Clear();
    }
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    queue_log(c, fmi2Error, "logStatusError", text);
}

/* ------------------------------------------------------------ call framing */
static Instance *as_instance(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    return (c && c->magic == INSTANCE_MAGIC) ? c : NULL;
}

static const char *modes_text(unsigned allowed, char *buf, size_t size) {
    buf[0] = '\0';
    for (unsigned m = 1; m <= M_ERROR; m <<= 1) {
        if (!(allowed & m)) continue;
        size_t len = strlen(buf);
        snprintf(buf + len, size - len, "%s%s", len ? " or " : "", mode_name(m));
    }
    return buf;
}

/* A refusal detected before the model is touched: logged, fmi2Error, the state is unchanged. */
static fmi2Status refuse(Instance *c, const char *fmt, ...) {
    char text[2048];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    queue_log(c, fmi2Error, "logStatusError", text);
    flush_log(c);
    return fmi2Error;
}

static fmi2Status check_mode(Instance *c, const char *fn, unsigned allowed) {
    if (c->mode & allowed) return fmi2OK;
    char buf[160];
    return refuse(c, "%s: %s is not allowed in state '%s' (expected: %s)", c->name, fn, mode_name(c->mode),
                  modes_text(allowed, buf, sizeof buf));
}

#define ENTER(comp, fn, allowed)                               \
    Instance *c = as_instance(comp);                           \
    if (!c) return fmi2Error;                                  \
    if (check_mode(c, fn, allowed) != fmi2OK) return fmi2Error

#define NEED_ARRAYS(fn, nvr, a, b)                                                               \
    do {                                                                                         \
        if ((nvr) > 0 && (!(a) || !(b)))                                                         \
            return refuse(c, "%s: %s: NULL value reference or value array with nvr = %zu", c->name, \
                          fn, (size_t)(nvr));                                                    \
    } while (0)

typedef struct {
    PyGILState_STATE gil;
    PyObject *saved_type, *saved_value, *saved_tb; /* an exception the host's thread already had */
} Gil;

static int gil_take(Instance *c, Gil *g, const char *fn) {
    if (!Py_IsInitialized()) {
        queue_logf(c, fmi2Error, "%s: %s: the Python interpreter is not running", c->name, fn);
        return 0;
    }
    g->gil = PyGILState_Ensure();
    PyErr_Fetch(&g->saved_type, &g->saved_value, &g->saved_tb);
    if (!names_ready()) {
        PyErr_Clear();
        PyErr_Restore(g->saved_type, g->saved_value, g->saved_tb);
        PyGILState_Release(g->gil);
        queue_logf(c, fmi2Error, "%s: %s: out of memory", c->name, fn);
        return 0;
    }
    return 1;
}

static void gil_give(Gil *g) {
    PyErr_Clear();
    PyErr_Restore(g->saved_type, g->saved_value, g->saved_tb);
    PyGILState_Release(g->gil);
}

/* End of a call: a model error puts the instance into the error state; the log is flushed. */
static fmi2Status finish(Instance *c, fmi2Status status) {
    if (status >= fmi2Error) c->mode = M_ERROR;
    flush_log(c);
    return status;
}

/* Run the slave's method `name` with args (a tuple, stolen; NULL without a pending exception means no arguments).
 * Returns the result, or NULL after reporting the exception. Needs the GIL. */
static PyObject *call_slave(Instance *c, PyObject *name, PyObject *args, const char *where) {
    if (!args && PyErr_Occurred()) { /* building the arguments failed */
        report_exception(c, where);
        return NULL;
    }
    if (!c->inst) {
        Py_XDECREF(args);
        queue_logf(c, fmi2Error, "%s: %s: the model instance does not exist (its creation failed); call fmi2Reset",
                   c->name, where);
        return NULL;
    }
    PyObject *method = PyObject_GetAttr(c->inst, name);
    PyObject *result = NULL;
    if (method) {
        result = args ? PyObject_Call(method, args, NULL) : PyObject_CallNoArgs(method);
        Py_DECREF(method);
    }
    Py_XDECREF(args);
    if (!result) report_exception(c, where);
    return result;
}

/* A call of a method without arguments whose result is ignored (initialization, terminate). */
static fmi2Status simple_call(Instance *c, const char *fn, PyObject *name, const char *where) {
    Gil g;
    if (!gil_take(c, &g, fn)) return fmi2Error;
    PyObject *r = call_slave(c, name, NULL, where);
    Py_XDECREF(r);
    drain(c);
    gil_give(&g);
    return r ? fmi2OK : fmi2Error;
}

/* The value references as a tuple of ints: the very object of the previous call through the same cache when they
 * are the same, so that a slave can key its per-block plans on the object. A new reference, or NULL. Needs the GIL. */
static PyObject *vr_tuple(VrCache *k, const fmi2ValueReference vr[], size_t nvr) {
    if (k->tuple && k->n == nvr && memcmp(k->vr, vr, nvr * sizeof *vr) == 0) return Py_NewRef(k->tuple);
    PyObject *t = PyTuple_New((Py_ssize_t)nvr);
    if (!t) return NULL;
    for (size_t i = 0; i < nvr; i++) {
        PyObject *o = PyLong_FromUnsignedLong(vr[i]);
        if (!o) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SetItem(t, (Py_ssize_t)i, o); /* steals o */
    }
    fmi2ValueReference *copy = malloc(nvr * sizeof *vr);
    if (copy) {
        memcpy(copy, vr, nvr * sizeof *vr);
        free(k->vr);
        k->vr = copy;
        k->n = nvr;
        PyObject *old = k->tuple;
        k->tuple = Py_NewRef(t);
        Py_XDECREF(old);
    }
    return t;
}

static void vr_cache_clear(VrCache *k) {
    Py_CLEAR(k->tuple);
    free(k->vr);
    k->vr = NULL;
    k->n = 0;
}

/* ------------------------------------------------------- file and URI helpers */
static int is_dir(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

static char *read_file(const char *path, size_t *size) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    char *buf = NULL;
    size_t n = 0, cap = 0;
    for (;;) {
        if (n + 4096 + 1 > cap) {
            cap = cap ? 2 * cap : 65536;
            char *grown = realloc(buf, cap);
            if (!grown) {
                free(buf);
                fclose(f);
                return NULL;
            }
            buf = grown;
        }
        size_t got = fread(buf + n, 1, cap - n - 1, f);
        n += got;
        if (got == 0) break;
    }
    fclose(f);
    buf[n] = '\0';
    if (size) *size = n;
    return buf;
}

static int hexval(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* The local path of a file: URI (file:///p, file://localhost/p, file:/p), percent-decoded. */
static char *uri_to_path(const char *uri) {
    const char *p;
    if (strncmp(uri, "file://localhost/", 17) == 0) p = uri + 16;
    else if (strncmp(uri, "file:///", 8) == 0) p = uri + 7;
    else if (strncmp(uri, "file:/", 6) == 0 && uri[6] != '/') p = uri + 5;
    else return NULL;
    char *out = malloc(strlen(p) + 1);
    if (!out) return NULL;
    char *q = out;
    while (*p) {
        if (*p == '%' && hexval(p[1]) >= 0 && hexval(p[2]) >= 0) {
            *q++ = (char)(hexval(p[1]) * 16 + hexval(p[2]));
            p += 3;
        } else {
            *q++ = *p++;
        }
    }
    *q = '\0';
    while (q > out + 1 && q[-1] == '/') *--q = '\0';
    if (strlen(out) != (size_t)(q - out)) { /* an encoded NUL */
        free(out);
        return NULL;
    }
    return out;
}

/* The value of attribute `name` inside the first <tag ...> of xml, or NULL. */
static char *xml_attribute(const char *xml, const char *tag, const char *name) {
    char open[64];
    snprintf(open, sizeof open, "<%s", tag);
    const char *start = xml;
    size_t tl = strlen(open);
    while ((start = strstr(start, open)) != NULL) {
        char next = start[tl];
        if (next == ' ' || next == '\t' || next == '\n' || next == '\r' || next == '>' || next == '/') break;
        start += tl;
    }
    if (!start) return NULL;
    const char *end = strchr(start, '>');
    if (!end) return NULL;
    size_t nl = strlen(name);
    for (const char *p = start + tl; p + nl < end; p++) {
        if ((p[-1] == ' ' || p[-1] == '\t' || p[-1] == '\n' || p[-1] == '\r') && strncmp(p, name, nl) == 0) {
            const char *q = p + nl;
            while (q < end && (*q == ' ' || *q == '\t' || *q == '\n' || *q == '\r')) q++;
            if (q >= end || *q != '=') continue;
            q++;
            while (q < end && (*q == ' ' || *q == '\t' || *q == '\n' || *q == '\r')) q++;
            if (q >= end || (*q != '"' && *q != '\'')) continue;
            char quote = *q++;
            const char *close = memchr(q, quote, (size_t)(end - q));
            if (!close) return NULL;
            char *out = malloc((size_t)(close - q) + 1);
            if (!out) return NULL;
            memcpy(out, q, (size_t)(close - q));
            out[close - q] = '\0';
            return out;
        }
    }
    return NULL;
}

static int xml_flag(const char *xml, const char *tag, const char *name) {
    char *v = xml_attribute(xml, tag, name);
    int on = v && (strcmp(v, "true") == 0 || strcmp(v, "1") == 0);
    free(v);
    return on;
}

/* ---------------------------------------------------------------- common */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ENTER(comp, "fmi2SetDebugLogging", M_ANY);
    if (nCategories > 0 && !categories)
        return refuse(c, "%s: fmi2SetDebugLogging: categories is NULL with nCategories = %zu", c->name, nCategories);
    for (size_t i = 0; i < nCategories; i++)
        if (!categories[i]) return refuse(c, "%s: fmi2SetDebugLogging: category %zu is NULL", c->name, i);
    char **copy = nCategories ? calloc(nCategories, sizeof *copy) : NULL;
    if (nCategories && !copy) return refuse(c, "%s: fmi2SetDebugLogging: out of memory", c->name);
    for (size_t i = 0; i < nCategories; i++) {
        copy[i] = strdup(categories[i]);
        if (!copy[i]) {
            for (size_t j = 0; j < i; j++) free(copy[j]);
            free(copy);
            return refuse(c, "%s: fmi2SetDebugLogging: out of memory", c->name);
        }
    }
    for (size_t i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
    c->categories = copy;
    c->n_categories = nCategories;
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* Import the slave module and find its Fmi2Slave subclass. Needs the GIL; NULL after a log. */
static PyObject *load_class(Instance *c) {
    PyObject *sys_path = PySys_GetObject("path"); /* borrowed */
    PyObject *entry = PyUnicode_DecodeFSDefault(c->resources);
    if (!sys_path || !PyList_Check(sys_path) || !entry) {
        Py_XDECREF(entry);
        if (PyErr_Occurred()) report_exception(c, "fmi2Instantiate (sys.path)");
        else queue_logf(c, fmi2Error, "%s: fmi2Instantiate: sys.path is not a list", c->name);
        return NULL;
    }
    for (Py_ssize_t i = PyList_Size(sys_path) - 1; i >= 0; i--) { /* the resources folder goes first, once */
        int same = PyObject_RichCompareBool(PyList_GetItem(sys_path, i), entry, Py_EQ);
        if (same == 1) PySequence_DelItem(sys_path, i);
        PyErr_Clear();
    }
    int inserted = PyList_Insert(sys_path, 0, entry);
    Py_DECREF(entry);
    if (inserted != 0) {
        report_exception(c, "fmi2Instantiate (sys.path)");
        return NULL;
    }
    PyObject *module = PyImport_ImportModule(c->module);
    if (!module) {
        char where[600];
        snprintf(where, sizeof where, "fmi2Instantiate: import %s", c->module);
        report_exception(c, where);
        return NULL;
    }
    PyObject *dict = PyModule_GetDict(module); /* borrowed */
    PyObject *key, *value, *best = NULL;
    Py_ssize_t pos = 0, best_depth = 0;
    while (dict && PyDict_Next(dict, &pos, &key, &value)) {
        if (!PyType_Check(value)) continue;
        PyObject *owner = PyObject_GetAttrString(value, "__module__");
        int here = owner && PyUnicode_Check(owner) && PyUnicode_CompareWithASCIIString(owner, c->module) == 0;
        Py_XDECREF(owner);
        PyErr_Clear();
        if (!here) continue;
        PyObject *mro = PyObject_GetAttrString(value, "__mro__");
        Py_ssize_t depth = (mro && PyTuple_Check(mro)) ? PyTuple_Size(mro) : 0;
        PyErr_Clear();
        for (Py_ssize_t i = 1; i < depth; i++) {
            PyObject *base = PyTuple_GetItem(mro, i); /* borrowed */
            PyObject *bmod = PyObject_GetAttrString(base, "__module__");
            PyObject *bname = PyObject_GetAttrString(base, "__name__");
            char *bm = (bmod && PyUnicode_Check(bmod)) ? str_of(bmod) : NULL;
            char *bn = (bname && PyUnicode_Check(bname)) ? str_of(bname) : NULL;
            int is_base = bm && bn && strncmp(bm, "pythonfmu", 9) == 0 && strcmp(bn, "Fmi2Slave") == 0;
            free(bm);
            free(bn);
            Py_XDECREF(bmod);
            Py_XDECREF(bname);
            PyErr_Clear();
            if (is_base) {
                if (i > best_depth) {
                    best = value;
                    best_depth = i;
                }
                break;
            }
        }
        Py_XDECREF(mro);
    }
    Py_XINCREF(best);
    Py_DECREF(module);
    if (!best)
        queue_logf(c, fmi2Error, "%s: fmi2Instantiate: module %s defines no subclass of pythonfmu.Fmi2Slave",
                   c->name, c->module);
    return best;
}

/* A new slave object of c->cls. Needs the GIL; NULL after a log. */
static PyObject *new_slave(Instance *c) {
    PyObject *resources = PyUnicode_DecodeFSDefault(c->resources);
    PyObject *kwargs = resources ? Py_BuildValue("{s:s,s:N,s:O,s:O}", "instance_name", c->name, "resources", resources,
                                                 "visible", c->visible ? Py_True : Py_False, "logger", Py_None)
                                 : NULL;
    PyObject *args = kwargs ? PyTuple_New(0) : NULL;
    PyObject *inst = args ? PyObject_Call(c->cls, args, kwargs) : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    if (!inst) report_exception(c, "creating the slave object");
    return inst;
}

static void free_instance_memory(Instance *c) {
    flush_log(c);
    c->magic = 0;
    free(c->name);
    free(c->resources);
    free(c->module);
    free(c->guid);
    for (size_t i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
    free(c->strings);
    free(c->log);
    free(c->get_vrs.vr); /* their tuples are released with the GIL in fmi2FreeInstance */
    free(c->set_vrs.vr);
    free(c);
}

static char *read_module_name(const char *resources) {
    size_t len = strlen(resources) + 32;
    char *path = malloc(len);
    if (!path) return NULL;
    snprintf(path, len, "%s/slavemodule.txt", resources);
    char *text = read_file(path, NULL);
    free(path);
    if (!text) return NULL;
    char *p = text;
    while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n') p++;
    char *e = p;
    while (*e && *e != '\r' && *e != '\n' && *e != ' ' && *e != '\t') e++;
    *e = '\0';
    char *name = *p ? strdup(p) : NULL;
    free(text);
    return name;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (!functions) return NULL;
    if (!instanceName) {
        log_early(functions, "", "fmi2Instantiate: instanceName is NULL");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_early(functions, instanceName, "%s: fmi2Instantiate: this FMU supports co-simulation only", instanceName);
        return NULL;
    }
    if (!fmuResourceLocation) {
        log_early(functions, instanceName, "%s: fmi2Instantiate: fmuResourceLocation is NULL", instanceName);
        return NULL;
    }
    Instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->magic = INSTANCE_MAGIC;
    c->cb = *functions;
    c->logging_on = loggingOn ? 1 : 0;
    c->visible = visible ? 1 : 0;
    c->mode = M_INSTANTIATED;
    c->name = strdup(instanceName);
    c->resources = uri_to_path(fmuResourceLocation);
    if (!c->name || !c->resources) {
        log_early(functions, instanceName, "%s: fmi2Instantiate: fmuResourceLocation '%s' is not a file: URI",
                  instanceName, fmuResourceLocation);
        free_instance_memory(c);
        return NULL;
    }
    if (!is_dir(c->resources)) {
        log_early(functions, instanceName, "%s: fmi2Instantiate: the resources folder %s does not exist",
                  instanceName, c->resources);
        free_instance_memory(c);
        return NULL;
    }
    c->module = read_module_name(c->resources);
    if (!c->module) {
        log_early(functions, instanceName, "%s: fmi2Instantiate: %s/slavemodule.txt is missing or empty",
                  instanceName, c->resources);
        free_instance_memory(c);
        return NULL;
    }
    /* modelDescription.xml sits next to resources/ in the unzipped FMU: GUID and capabilities */
    size_t len = strlen(c->resources) + 32;
    char *md_path = malloc(len);
    char *xml = NULL;
    if (md_path) {
        snprintf(md_path, len, "%s/../modelDescription.xml", c->resources);
        xml = read_file(md_path, NULL);
        free(md_path);
    }
    if (xml) {
        c->guid = xml_attribute(xml, "fmiModelDescription", "guid");
        c->can_state = xml_flag(xml, "CoSimulation", "canGetAndSetFMUstate");
        c->can_serialize = c->can_state && xml_flag(xml, "CoSimulation", "canSerializeFMUstate");
        free(xml);
        if (c->guid && (!fmuGUID || strcmp(c->guid, fmuGUID) != 0)) {
            log_early(functions, instanceName, "%s: fmi2Instantiate: fmuGUID '%s' does not match this FMU's GUID '%s'",
                      instanceName, fmuGUID ? fmuGUID : "(NULL)", c->guid);
            free_instance_memory(c);
            return NULL;
        }
    } else {
        queue_logf(c, fmi2Warning, "%s: fmi2Instantiate: no modelDescription.xml next to %s: the GUID is not checked "
                   "and the FMU state functions are disabled", c->name, c->resources);
    }

    pthread_once(&py_once, py_start);
    if (!Py_IsInitialized()) {
        log_early(functions, instanceName, "%s: fmi2Instantiate: the Python interpreter is not running", instanceName);
        free_instance_memory(c);
        return NULL;
    }
    Gil g;
    if (!gil_take(c, &g, "fmi2Instantiate")) {
        free_instance_memory(c);
        return NULL;
    }
    c->cls = load_class(c);
    if (c->cls) c->inst = new_slave(c);
    drain(c);
    int ok = c->inst != NULL;
    if (!ok) Py_CLEAR(c->cls);
    gil_give(&g);
    if (!ok) {
        free_instance_memory(c); /* flushes the log first */
        return NULL;
    }
    flush_log(c);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    Instance *c = as_instance(comp);
    if (!c) return;
    if ((c->cls || c->inst) && Py_IsInitialized()) {
        PyGILState_STATE gil = PyGILState_Ensure();
        PyObject *t, *v, *tb;
        PyErr_Fetch(&t, &v, &tb);
        drain(c);
        Py_CLEAR(c->inst);
        Py_CLEAR(c->cls);
        vr_cache_clear(&c->get_vrs);
        vr_cache_clear(&c->set_vrs);
        PyErr_Clear();
        PyErr_Restore(t, v, tb);
        PyGILState_Release(gil);
    }
    free_instance_memory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ENTER(comp, "fmi2SetupExperiment", M_INSTANTIATED);
    if (!isfinite(startTime)) return refuse(c, "%s: fmi2SetupExperiment: startTime %g is not finite", c->name, startTime);
    Gil g;
    if (!gil_take(c, &g, "fmi2SetupExperiment")) return finish(c, fmi2Error);
    PyObject *args = Py_BuildValue("(dNN)", startTime,
                                   stopTimeDefined ? PyFloat_FromDouble(stopTime) : Py_NewRef(Py_None),
                                   toleranceDefined ? PyFloat_FromDouble(tolerance) : Py_NewRef(Py_None));
    PyObject *r = call_slave(c, n_setup, args, "setup_experiment");
    Py_XDECREF(r);
    drain(c);
    gil_give(&g);
    if (!r) return finish(c, fmi2Error);
    c->setup_done = 1;
    c->time = startTime;
    return finish(c, fmi2OK);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    ENTER(comp, "fmi2EnterInitializationMode", M_INSTANTIATED);
    if (!c->setup_done)
        return refuse(c, "%s: fmi2EnterInitializationMode: call fmi2SetupExperiment first", c->name);
    fmi2Status s = simple_call(c, "fmi2EnterInitializationMode", n_enter, "enter_initialization_mode");
    if (s == fmi2OK) c->mode = M_INIT;
    return finish(c, s);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    ENTER(comp, "fmi2ExitInitializationMode", M_INIT);
    fmi2Status s = simple_call(c, "fmi2ExitInitializationMode", n_exit, "exit_initialization_mode");
    if (s == fmi2OK) c->mode = M_STEP;
    return finish(c, s);
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    ENTER(comp, "fmi2Terminate", M_STEP | M_ERROR);
    fmi2Status s = simple_call(c, "fmi2Terminate", n_terminate, "terminate");
    if (s == fmi2OK) c->mode = M_TERMINATED;
    return finish(c, s);
}

fmi2Status fmi2Reset(fmi2Component comp) {
    ENTER(comp, "fmi2Reset", M_ANY);
    Gil g;
    if (!gil_take(c, &g, "fmi2Reset")) return finish(c, fmi2Error);
    drain(c);
    Py_CLEAR(c->inst);
    PyObject *fresh = c->cls ? new_slave(c) : NULL;
    c->inst = fresh;
    drain(c);
    gil_give(&g);
    if (!fresh) return finish(c, fmi2Error);
    c->mode = M_INSTANTIATED;
    c->setup_done = 0;
    c->time = 0.0;
    return finish(c, fmi2OK);
}

/* ------------------------------------------------------------- get and set */
#define GET_ALLOWED (M_INIT | M_STEP | M_TERMINATED | M_ERROR)
#define SET_ALLOWED (M_INSTANTIATED | M_INIT | M_STEP)

typedef int (*Convert)(PyObject *item, size_t i, void *values);

static int to_real(PyObject *item, size_t i, void *values) {
    double v = PyFloat_AsDouble(item);
    if (v == -1.0 && PyErr_Occurred()) return 0;
    ((fmi2Real *)values)[i] = v;
    return 1;
}

static int to_integer(PyObject *item, size_t i, void *values) {
    long v = PyLong_AsLong(item);
    if (v == -1 && PyErr_Occurred()) return 0;
    if (v < INT_MIN || v > INT_MAX) {
        PyErr_Format(PyExc_OverflowError, "value %ld does not fit an fmi2Integer", v);
        return 0;
    }
    ((fmi2Integer *)values)[i] = (fmi2Integer)v;
    return 1;
}

static int to_boolean(PyObject *item, size_t i, void *values) {
    int v = PyObject_IsTrue(item);
    if (v < 0) return 0;
    ((fmi2Boolean *)values)[i] = v ? fmi2True : fmi2False;
    return 1;
}

/* Call get_xxx(vrs) and convert its sequence result into values[]. Needs the GIL. */
static int get_values(Instance *c, PyObject *name, const char *where, const fmi2ValueReference vr[], size_t nvr,
                      void *values, Convert convert) {
    PyObject *vrs = vr_tuple(&c->get_vrs, vr, nvr);
    PyObject *args = vrs ? PyTuple_Pack(1, vrs) : NULL;
    Py_XDECREF(vrs);
    if (!args) {
        report_exception(c, where);
        return 0;
    }
    PyObject *r = call_slave(c, name, args, where);
    if (!r) return 0;
    PyObject *seq = as_list(r);
    Py_DECREF(r);
    int ok = seq != NULL;
    if (ok && (size_t)PyList_Size(seq) != nvr) {
        PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu value references", where, PyList_Size(seq),
                     nvr);
        ok = 0;
    }
    for (size_t i = 0; ok && i < nvr; i++) ok = convert(PyList_GetItem(seq, (Py_ssize_t)i), i, values);
    Py_XDECREF(seq);
    if (!ok) report_exception(c, where);
    return ok;
}

static fmi2Status get_call(Instance *c, const char *fn, PyObject **name, const char *where,
                           const fmi2ValueReference vr[], size_t nvr, void *values, Convert convert) {
    if (nvr == 0) return fmi2OK;
    Gil g;
    if (!gil_take(c, &g, fn)) return finish(c, fmi2Error);
    int ok = get_values(c, *name, where, vr, nvr, values, convert);
    drain(c);
    gil_give(&g);
    return finish(c, ok ? fmi2OK : fmi2Error);
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ENTER(comp, "fmi2GetReal", GET_ALLOWED);
    NEED_ARRAYS("fmi2GetReal", nvr, vr, value);
    return get_call(c, "fmi2GetReal", &n_get_real, "get_real", vr, nvr, value, to_real);
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ENTER(comp, "fmi2GetInteger", GET_ALLOWED);
    NEED_ARRAYS("fmi2GetInteger", nvr, vr, value);
    return get_call(c, "fmi2GetInteger", &n_get_integer, "get_integer", vr, nvr, value, to_integer);
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ENTER(comp, "fmi2GetBoolean", GET_ALLOWED);
    NEED_ARRAYS("fmi2GetBoolean", nvr, vr, value);
    return get_call(c, "fmi2GetBoolean", &n_get_boolean, "get_boolean", vr, nvr, value, to_boolean);
}

/* Strings are collected as Python objects first, then copied into one C block (c->strings). */
static int to_string_object(PyObject *item, size_t i, void *values) {
    if (!PyUnicode_Check(item)) {
        PyErr_Format(PyExc_TypeError, "get_string returned a value that is not a str: %R", item);
        return 0;
    }
    ((PyObject **)values)[i] = item;
    return 1;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ENTER(comp, "fmi2GetString", GET_ALLOWED);
    NEED_ARRAYS("fmi2GetString", nvr, vr, value);
    if (nvr == 0) return fmi2OK;
    PyObject **items = calloc(nvr, sizeof *items);
    if (!items) return refuse(c, "%s: fmi2GetString: out of memory", c->name);
    Gil g;
    if (!gil_take(c, &g, "fmi2GetString")) {
        free(items);
        return finish(c, fmi2Error);
    }
    /* get_values borrows the items from the sequence; hold the result alive while copying */
    int ok = 0;
    PyObject *vrs = vr_tuple(&c->get_vrs, vr, nvr);
    PyObject *args = vrs ? PyTuple_Pack(1, vrs) : NULL;
    Py_XDECREF(vrs);
    PyObject *r = args ? call_slave(c, n_get_string, args, "get_string") : NULL;
    if (!args) report_exception(c, "get_string");
    PyObject *seq = r ? as_list(r) : NULL;
    if (r) {
        ok = seq != NULL;
        if (ok && (size_t)PyList_Size(seq) != nvr) {
            PyErr_Format(PyExc_ValueError, "get_string returned %zd values for %zu value references",
                         PyList_Size(seq), nvr);
            ok = 0;
        }
        for (size_t i = 0; ok && i < nvr; i++) ok = to_string_object(PyList_GetItem(seq, (Py_ssize_t)i), i, items);
        size_t total = 0;
        for (size_t i = 0; ok && i < nvr; i++) {
            Py_ssize_t n;
            const char *u = PyUnicode_AsUTF8AndSize(items[i], &n);
            if (!u) ok = 0;
            else total += (size_t)n + 1;
        }
        char *block = ok ? malloc(total ? total : 1) : NULL;
        if (ok && !block) {
            PyErr_NoMemory();
            ok = 0;
        }
        if (ok) {
            char *p = block;
            for (size_t i = 0; i < nvr; i++) {
                Py_ssize_t n;
                const char *u = PyUnicode_AsUTF8AndSize(items[i], &n);
                memcpy(p, u, (size_t)n + 1);
                value[i] = p;
                p += n + 1;
            }
            free(c->strings);
            c->strings = block;
        }
        if (!ok) report_exception(c, "get_string");
        Py_XDECREF(seq);
        Py_DECREF(r);
    }
    free(items);
    drain(c);
    gil_give(&g);
    return finish(c, ok ? fmi2OK : fmi2Error);
}

typedef PyObject *(*Make)(const void *values, size_t i);

static PyObject *make_real(const void *values, size_t i) { return PyFloat_FromDouble(((const fmi2Real *)values)[i]); }
static PyObject *make_integer(const void *values, size_t i) { return PyLong_FromLong(((const fmi2Integer *)values)[i]); }
static PyObject *make_boolean(const void *values, size_t i) { return PyBool_FromLong(((const fmi2Boolean *)values)[i]); }
static PyObject *make_string(const void *values, size_t i) {
    const char *s = ((const fmi2String *)values)[i];
    if (!s) {
        PyErr_Format(PyExc_ValueError, "value[%zu] is NULL", i);
        return NULL;
    }
    return PyUnicode_FromString(s);
}

static fmi2Status set_call(Instance *c, const char *fn, PyObject **name, const char *where,
                           const fmi2ValueReference vr[], size_t nvr, const void *values, Make make) {
    if (nvr == 0) return fmi2OK;
    Gil g;
    if (!gil_take(c, &g, fn)) return finish(c, fmi2Error);
    PyObject *vrs = vr_tuple(&c->set_vrs, vr, nvr);
    PyObject *vals = vrs ? PyList_New((Py_ssize_t)nvr) : NULL;
    int ok = vals != NULL;
    for (size_t i = 0; ok && i < nvr; i++) {
        PyObject *o = make(values, i);
        if (o) PyList_SetItem(vals, (Py_ssize_t)i, o);
        else ok = 0;
    }
    PyObject *args = ok ? PyTuple_Pack(2, vrs, vals) : NULL;
    Py_XDECREF(vrs);
    Py_XDECREF(vals);
    PyObject *r = NULL;
    if (args) r = call_slave(c, *name, args, where);
    else report_exception(c, where);
    ok = r != NULL;
    Py_XDECREF(r);
    drain(c);
    gil_give(&g);
    return finish(c, ok ? fmi2OK : fmi2Error);
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ENTER(comp, "fmi2SetReal", SET_ALLOWED);
    NEED_ARRAYS("fmi2SetReal", nvr, vr, value);
    return set_call(c, "fmi2SetReal", &n_set_real, "set_real", vr, nvr, value, make_real);
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ENTER(comp, "fmi2SetInteger", SET_ALLOWED);
    NEED_ARRAYS("fmi2SetInteger", nvr, vr, value);
    return set_call(c, "fmi2SetInteger", &n_set_integer, "set_integer", vr, nvr, value, make_integer);
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ENTER(comp, "fmi2SetBoolean", SET_ALLOWED);
    NEED_ARRAYS("fmi2SetBoolean", nvr, vr, value);
    return set_call(c, "fmi2SetBoolean", &n_set_boolean, "set_boolean", vr, nvr, value, make_boolean);
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ENTER(comp, "fmi2SetString", SET_ALLOWED);
    NEED_ARRAYS("fmi2SetString", nvr, vr, value);
    return set_call(c, "fmi2SetString", &n_set_string, "set_string", vr, nvr, value, make_string);
}

/* --------------------------------------------------------------- FMU state */
static State *as_state(fmi2FMUstate s) {
    State *st = (State *)s;
    return (st && st->magic == STATE_MAGIC) ? st : NULL;
}

static fmi2Status need_state_support(Instance *c, const char *fn, int serialize) {
    if (!c->can_state)
        return refuse(c, "%s: %s is not supported: the modelDescription declares canGetAndSetFMUstate=\"false\"",
                      c->name, fn);
    if (serialize && !c->can_serialize)
        return refuse(c, "%s: %s is not supported: the modelDescription declares canSerializeFMUstate=\"false\"",
                      c->name, fn);
    return fmi2OK;
}

/* Store py (a new reference) in a State: reuse *slot when it is one, else allocate one. */
static State *store_state(State *reuse, PyObject *py) {
    State *st = reuse ? reuse : calloc(1, sizeof *st);
    if (!st) return NULL;
    Py_XDECREF(st->py);
    Py_CLEAR(st->bytes);
    st->magic = STATE_MAGIC;
    st->py = py;
    return st;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    ENTER(comp, "fmi2GetFMUstate", M_ANY);
    if (need_state_support(c, "fmi2GetFMUstate", 0) != fmi2OK) return fmi2Error;
    if (!FMUstate) return refuse(c, "%s: fmi2GetFMUstate: FMUstate is NULL", c->name);
    State *reuse = NULL;
    if (*FMUstate) {
        reuse = as_state(*FMUstate);
        if (!reuse) return refuse(c, "%s: fmi2GetFMUstate: *FMUstate is not a state of this library", c->name);
    }
    Gil g;
    if (!gil_take(c, &g, "fmi2GetFMUstate")) return finish(c, fmi2Error);
    PyObject *py = call_slave(c, n_get_state, NULL, "_get_fmu_state");
    State *st = py ? store_state(reuse, py) : NULL;
    if (py && !st) {
        Py_DECREF(py);
        queue_logf(c, fmi2Error, "%s: fmi2GetFMUstate: out of memory", c->name);
    }
    drain(c);
    gil_give(&g);
    if (!st) return finish(c, fmi2Error);
    st->mode = c->mode;
    st->setup_done = c->setup_done;
    st->time = c->time;
    *FMUstate = st;
    return finish(c, fmi2OK);
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate) {
    ENTER(comp, "fmi2SetFMUstate", M_ANY);
    if (need_state_support(c, "fmi2SetFMUstate", 0) != fmi2OK) return fmi2Error;
    State *st = as_state(FMUstate);
    if (!st) return refuse(c, "%s: fmi2SetFMUstate: FMUstate is NULL or not a state of this library", c->name);
    Gil g;
    if (!gil_take(c, &g, "fmi2SetFMUstate")) return finish(c, fmi2Error);
    PyObject *r = call_slave(c, n_set_state, PyTuple_Pack(1, st->py), "_set_fmu_state");
    Py_XDECREF(r);
    drain(c);
    gil_give(&g);
    if (!r) return finish(c, fmi2Error);
    c->mode = st->mode;
    c->setup_done = st->setup_done;
    c->time = st->time;
    return finish(c, fmi2OK);
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    ENTER(comp, "fmi2FreeFMUstate", M_ANY);
    if (need_state_support(c, "fmi2FreeFMUstate", 0) != fmi2OK) return fmi2Error;
    if (!FMUstate) return refuse(c, "%s: fmi2FreeFMUstate: FMUstate is NULL", c->name);
    if (!*FMUstate) return fmi2OK;
    State *st = as_state(*FMUstate);
    if (!st) return refuse(c, "%s: fmi2FreeFMUstate: *FMUstate is not a state of this library", c->name);
    Gil g;
    if (!gil_take(c, &g, "fmi2FreeFMUstate")) return finish(c, fmi2Error);
    Py_CLEAR(st->py);
    Py_CLEAR(st->bytes);
    gil_give(&g);
    st->magic = 0;
    free(st);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Serialized layout (integers little-endian): "CCFMI2ST", u32 version, u32 mode, u32 setup_done,
 * u64 bits of time, u32 GUID length, GUID bytes, u64 payload length, payload (_fmu_state_to_bytes). */
static size_t header_size(const Instance *c) { return 8 + 4 + 4 + 4 + 8 + 4 + (c->guid ? strlen(c->guid) : 0) + 8; }

static void put_u32(unsigned char *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static void put_u64(unsigned char *p, uint64_t v) {
    for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static uint32_t get_u32(const unsigned char *p) {
    uint32_t v = 0;
    for (int i = 0; i < 4; i++) v |= (uint32_t)p[i] << (8 * i);
    return v;
}
static uint64_t get_u64(const unsigned char *p) {
    uint64_t v = 0;
    for (int i = 0; i < 8; i++) v |= (uint64_t)p[i] << (8 * i);
    return v;
}

/* st->bytes = _fmu_state_to_bytes(st->py), once. Needs the GIL. */
static int state_bytes(Instance *c, State *st) {
    if (st->bytes) return 1;
    if (!c->inst) {
        queue_logf(c, fmi2Error, "%s: the model instance does not exist; call fmi2Reset", c->name);
        return 0;
    }
    PyObject *r = call_slave(c, n_to_bytes, PyTuple_Pack(1, st->py), "_fmu_state_to_bytes");
    if (!r) return 0;
    PyObject *b = PyBytes_Check(r) ? Py_NewRef(r) : PyBytes_FromObject(r);
    Py_DECREF(r);
    if (!b) {
        report_exception(c, "_fmu_state_to_bytes");
        return 0;
    }
    st->bytes = b;
    return 1;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size) {
    ENTER(comp, "fmi2SerializedFMUstateSize", M_ANY);
    if (need_state_support(c, "fmi2SerializedFMUstateSize", 1) != fmi2OK) return fmi2Error;
    State *st = as_state(FMUstate);
    if (!st || !size)
        return refuse(c, "%s: fmi2SerializedFMUstateSize: FMUstate or size is NULL (or not a state of this library)",
                      c->name);
    Gil g;
    if (!gil_take(c, &g, "fmi2SerializedFMUstateSize")) return finish(c, fmi2Error);
    int ok = state_bytes(c, st);
    if (ok) *size = header_size(c) + (size_t)PyBytes_Size(st->bytes);
    drain(c);
    gil_give(&g);
    return finish(c, ok ? fmi2OK : fmi2Error);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ENTER(comp, "fmi2SerializeFMUstate", M_ANY);
    if (need_state_support(c, "fmi2SerializeFMUstate", 1) != fmi2OK) return fmi2Error;
    State *st = as_state(FMUstate);
    if (!st || !serializedState)
        return refuse(c, "%s: fmi2SerializeFMUstate: FMUstate or serializedState is NULL (or not a state of this "
                      "library)", c->name);
    Gil g;
    if (!gil_take(c, &g, "fmi2SerializeFMUstate")) return finish(c, fmi2Error);
    int ok = state_bytes(c, st);
    size_t payload = ok ? (size_t)PyBytes_Size(st->bytes) : 0;
    size_t need = header_size(c) + payload;
    if (ok && size < need) {
        queue_logf(c, fmi2Error, "%s: fmi2SerializeFMUstate: size %zu is smaller than the serialized size %zu "
                   "(fmi2SerializedFMUstateSize)", c->name, size, need);
        ok = 0;
    }
    if (ok) {
        unsigned char *p = (unsigned char *)serializedState;
        size_t gl = c->guid ? strlen(c->guid) : 0;
        uint64_t tbits;
        memcpy(&tbits, &st->time, sizeof tbits);
        memcpy(p, SERIAL_MAGIC, 8);
        put_u32(p + 8, SERIAL_VERSION);
        put_u32(p + 12, st->mode);
        put_u32(p + 16, (uint32_t)st->setup_done);
        put_u64(p + 20, tbits);
        put_u32(p + 28, (uint32_t)gl);
        if (gl) memcpy(p + 32, c->guid, gl);
        put_u64(p + 32 + gl, payload);
        memcpy(p + 40 + gl, PyBytes_AsString(st->bytes), payload);
    }
    drain(c);
    gil_give(&g);
    return finish(c, ok ? fmi2OK : fmi2Error);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ENTER(comp, "fmi2DeSerializeFMUstate", M_ANY);
    if (need_state_support(c, "fmi2DeSerializeFMUstate", 1) != fmi2OK) return fmi2Error;
    if (!serializedState || !FMUstate)
        return refuse(c, "%s: fmi2DeSerializeFMUstate: serializedState or FMUstate is NULL", c->name);
    State *reuse = NULL;
    if (*FMUstate) {
        reuse = as_state(*FMUstate);
        if (!reuse) return refuse(c, "%s: fmi2DeSerializeFMUstate: *FMUstate is not a state of this library", c->name);
    }
    const unsigned char *p = (const unsigned char *)serializedState;
    if (size < 40 || memcmp(p, SERIAL_MAGIC, 8) != 0 || get_u32(p + 8) != SERIAL_VERSION)
        return refuse(c, "%s: fmi2DeSerializeFMUstate: not a serialized state of this library (format %u)", c->name,
                      SERIAL_VERSION);
    uint32_t mode = get_u32(p + 12), setup = get_u32(p + 16), gl = get_u32(p + 28);
    if (gl > size - 40) return refuse(c, "%s: fmi2DeSerializeFMUstate: truncated state", c->name);
    uint64_t payload = get_u64(p + 32 + gl);
    if (payload != size - 40 - gl) return refuse(c, "%s: fmi2DeSerializeFMUstate: truncated state", c->name);
    if (mode != M_INSTANTIATED && mode != M_INIT && mode != M_STEP && mode != M_TERMINATED && mode != M_ERROR)
        return refuse(c, "%s: fmi2DeSerializeFMUstate: invalid state (mode %u)", c->name, mode);
    size_t own = c->guid ? strlen(c->guid) : 0;
    if (c->guid && gl && (gl != own || memcmp(p + 32, c->guid, gl) != 0))
        return refuse(c, "%s: fmi2DeSerializeFMUstate: the state belongs to an FMU with another GUID (%.*s)", c->name,
                      (int)gl, (const char *)(p + 32));
    double time;
    uint64_t tbits = get_u64(p + 20);
    memcpy(&time, &tbits, sizeof time);
    Gil g;
    if (!gil_take(c, &g, "fmi2DeSerializeFMUstate")) return finish(c, fmi2Error);
    PyObject *bytes = PyBytes_FromStringAndSize((const char *)(p + 40 + gl), (Py_ssize_t)payload);
    PyObject *py = NULL;
    if (bytes) py = call_slave(c, n_from_bytes, PyTuple_Pack(1, bytes), "_fmu_state_from_bytes");
    else report_exception(c, "fmi2DeSerializeFMUstate");
    Py_XDECREF(bytes);
    State *st = py ? store_state(reuse, py) : NULL;
    if (py && !st) {
        Py_DECREF(py);
        queue_logf(c, fmi2Error, "%s: fmi2DeSerializeFMUstate: out of memory", c->name);
    }
    drain(c);
    gil_give(&g);
    if (!st) return finish(c, fmi2Error);
    st->mode = mode;
    st->setup_done = setup ? 1 : 0;
    st->time = time;
    *FMUstate = st;
    return finish(c, fmi2OK);
}

/* ------------------------------------------------------- not supported */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    Instance *c = as_instance(comp);
    if (!c) return fmi2Error;
    return refuse(c, "%s: fmi2GetDirectionalDerivative is not supported", c->name);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    Instance *c = as_instance(comp);
    if (!c) return fmi2Error;
    return refuse(c, "%s: fmi2SetRealInputDerivatives is not supported (canInterpolateInputs=\"false\")", c->name);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    Instance *c = as_instance(comp);
    if (!c) return fmi2Error;
    return refuse(c, "%s: fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder=0)", c->name);
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    Instance *c = as_instance(comp);
    if (!c) return fmi2Error;
    return refuse(c, "%s: fmi2CancelStep is not supported: fmi2DoStep is synchronous", c->name);
}

/* -------------------------------------------------------------- stepping */
fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(comp, "fmi2DoStep", M_STEP);
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize) || communicationStepSize <= 0.0)
        return refuse(c, "%s: fmi2DoStep: expected a finite currentCommunicationPoint and a finite "
                      "communicationStepSize > 0, got %.17g and %.17g", c->name, currentCommunicationPoint,
                      communicationStepSize);
    Gil g;
    if (!gil_take(c, &g, "fmi2DoStep")) return finish(c, fmi2Error);
    PyObject *r = call_slave(c, n_step, Py_BuildValue("(dd)", currentCommunicationPoint, communicationStepSize),
                             "do_step");
    int accepted = r ? PyObject_IsTrue(r) : -1;
    if (accepted < 0 && r) report_exception(c, "do_step (truth value of its result)");
    Py_XDECREF(r);
    drain(c);
    gil_give(&g);
    if (accepted == 0)
        queue_logf(c, fmi2Error, "%s: fmi2DoStep: the model refused the step from t = %.17g s with h = %.17g s "
                   "(do_step returned False)", c->name, currentCommunicationPoint, communicationStepSize);
    if (accepted != 1) return finish(c, fmi2Error);
    c->time = currentCommunicationPoint + communicationStepSize;
    return finish(c, fmi2OK);
}

/* --------------------------------------------------------- status inquiry */
#define STATUS_ALLOWED M_STEP

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    ENTER(comp, "fmi2GetStatus", STATUS_ALLOWED);
    return fmi2Discard; /* fmi2DoStepStatus exists only for asynchronous steps (fmi2Pending) */
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    ENTER(comp, "fmi2GetRealStatus", STATUS_ALLOWED);
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    if (!value) return refuse(c, "%s: fmi2GetRealStatus: value is NULL", c->name);
    *value = c->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    ENTER(comp, "fmi2GetIntegerStatus", STATUS_ALLOWED);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    ENTER(comp, "fmi2GetBooleanStatus", STATUS_ALLOWED);
    if (s != fmi2Terminated) return fmi2Discard;
    if (!value) return refuse(c, "%s: fmi2GetBooleanStatus: value is NULL", c->name);
    *value = fmi2False; /* the slave never asks to end the simulation (no fmi2Discard from fmi2DoStep) */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    ENTER(comp, "fmi2GetStringStatus", STATUS_ALLOWED);
    return fmi2Discard;
}
