/*
 * python_bridge.c: the Python side of the export library (python_bridge.h).
 *
 * The library is not linked against libpython: it uses the interpreter the host has loaded (a
 * Python host, or a native host that preloads libpython). If that interpreter is not
 * initialized, the first slave_open initializes it and releases the GIL; every call takes the
 * GIL with PyGILState_Ensure, from any thread. The interpreter is never finalized and nothing
 * here runs at process exit (no destructor, atexit handler or static object with a destructor).
 */
#define _POSIX_C_SOURCE 200809L
#define PY_SSIZE_T_CLEAN
#ifndef Py_LIMITED_API
#define Py_LIMITED_API 0x030A0000 /* the stable ABI: one binary for every Python >= 3.10 */
#endif
#include <Python.h>

#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "python_bridge.h"

#define TRACEBACK_LINES 8

/* The value references of the last get (or set) call, and the Python tuple made of them. */
typedef struct {
    uint32_t *vr;
    size_t n;
    PyObject *tuple;
} VrCache;

struct Slave {
    char *name, *resources, *module, *base_package, *base_class;
    int visible;
    PyObject *cls, *obj;
    VrCache get_vrs, set_vrs;
    char *strings; /* storage of the last VALUE_STRING get */
};

struct SlaveState {
    PyObject *state;
    PyObject *bytes; /* bytes(to_bytes(state)), once serialized */
};

/* The bridge's own names in the slave protocol (a SlaveMethod serves as an interned name). */
static SlaveMethod GET_LOG_QUEUE = SLAVE_METHOD("_get_log_queue");
static SlaveMethod MSG = SLAVE_METHOD("msg");
static SlaveMethod CATEGORY = SLAVE_METHOD("category");
static SlaveMethod STATUS = SLAVE_METHOD("status");

/* ------------------------------------------------------------ interpreter */
static pthread_once_t py_once = PTHREAD_ONCE_INIT;

static void py_start(void) {
    if (Py_IsInitialized()) return;
    Py_InitializeEx(0);  /* no signal handlers: the host owns them */
    PyEval_SaveThread(); /* release the GIL; every call takes it with PyGILState_Ensure */
}

typedef struct {
    PyGILState_STATE gil;
    PyObject *type, *value, *tb; /* an exception the calling thread already had */
} Gil;

static int gil_take(Gil *g) {
    if (!Py_IsInitialized()) return 0;
    g->gil = PyGILState_Ensure();
    PyErr_Fetch(&g->type, &g->value, &g->tb);
    return 1;
}

static void gil_give(Gil *g) {
    PyErr_Clear();
    PyErr_Restore(g->type, g->value, g->tb);
    PyGILState_Release(g->gil);
}

/* The Python string of a name, interned on first use. Needs the GIL; NULL with an exception set. */
static PyObject *interned(SlaveMethod *m) {
    if (!m->handle) m->handle = PyUnicode_InternFromString(m->name);
    return m->handle;
}

/* ------------------------------------------------------------------ logging */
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

/* An attribute of a log item, or NULL (no exception left set). */
static PyObject *item_attr(PyObject *item, SlaveMethod *name) {
    PyObject *key = interned(name);
    PyObject *value = key ? PyObject_GetAttr(item, key) : NULL;
    PyErr_Clear();
    return value;
}

/* Move the slave's log queue into log. Needs the GIL; leaves no exception set. */
static void drain(Slave *s, LogQueue *log) {
    PyObject *name = s->obj ? interned(&GET_LOG_QUEUE) : NULL;
    PyObject *q = name ? PyObject_CallMethodObjArgs(s->obj, name, NULL) : NULL;
    PyObject *items = q ? as_list(q) : NULL;
    Py_ssize_t n = items ? PyList_Size(items) : 0;
    PyErr_Clear();
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyList_GetItem(items, i);
        LogStatus status = LOG_OK;
        PyObject *st = item_attr(item, &STATUS);
        long v = st ? PyLong_AsLong(st) : LOG_OK;
        if (v >= LOG_OK && v <= LOG_FATAL) status = (LogStatus)v;
        Py_XDECREF(st);
        PyErr_Clear();
        PyObject *cat = item_attr(item, &CATEGORY);
        char *category = (cat && PyUnicode_Check(cat)) ? str_of(cat) : NULL;
        Py_XDECREF(cat);
        PyObject *msg = item_attr(item, &MSG);
        char *text = str_of(msg);
        Py_XDECREF(msg);
        log_add(log, status, category, text ? text : "(the message could not be converted to text)");
        free(category);
        free(text);
    }
    Py_XDECREF(items);
    if (n > 0) {
        if (PyList_Check(q)) PyList_SetSlice(q, 0, n, NULL);
        else Py_XDECREF(PyObject_CallMethod(q, "clear", NULL));
    }
    Py_XDECREF(q);
    PyErr_Clear();
}

/* Append the last lines of text to buf. */
static void append_tail(char *buf, size_t size, const char *text, int lines) {
    const char *start = text + strlen(text);
    while (start > text && start[-1] == '\n') start--;
    const char *end = start;
    int seen = 0;
    while (start > text) {
        if (start[-1] == '\n' && ++seen == lines) break;
        start--;
    }
    size_t len = strlen(buf);
    snprintf(buf + len, size - len, "\n%.*s", (int)(end - start), start);
}

/* The pending Python exception becomes one error message (type, message, last traceback lines),
 * after the slave's queued messages. Needs the GIL; clears the exception. */
static void report_exception(Slave *s, LogQueue *log, const char *where) {
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    if (value && tb) PyException_SetTraceback(value, tb);
    drain(s, log);
    char text[4096];
    PyObject *tn = type ? PyObject_GetAttrString(type, "__name__") : NULL;
    char *tname = str_of(tn);
    Py_XDECREF(tn);
    char *msg = str_of(value);
    snprintf(text, sizeof text, "%s: %s raised %s: %s", s->name, where, tname ? tname : "an exception",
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
    log_add(log, LOG_ERROR, NULL, text);
}

/* --------------------------------------------------------------- call framing */
/* Take the GIL for a call on s; 0 after queueing why. */
static int begin(Slave *s, Gil *g, LogQueue *log) {
    if (gil_take(g)) return 1;
    log_addf(log, LOG_ERROR, "%s: the Python interpreter is not running", s->name);
    return 0;
}

/* End a call on s: its log queue is moved into log, the GIL released. */
static void end(Slave *s, Gil *g, LogQueue *log) {
    drain(s, log);
    gil_give(g);
}

/* method(*args) on the slave object, args a tuple (stolen; NULL: building it failed). Needs the GIL;
 * NULL after queueing why. */
static PyObject *call(Slave *s, SlaveMethod *method, PyObject *args, LogQueue *log) {
    if (!args) {
        report_exception(s, log, method->name);
        return NULL;
    }
    if (!s->obj) {
        Py_DECREF(args);
        log_addf(log, LOG_ERROR, "%s: %s: the slave object does not exist (creating it failed at the last reset)",
                 s->name, method->name);
        return NULL;
    }
    PyObject *name = interned(method);
    PyObject *fn = name ? PyObject_GetAttr(s->obj, name) : NULL;
    PyObject *result = fn ? PyObject_Call(fn, args, NULL) : NULL;
    Py_XDECREF(fn);
    Py_DECREF(args);
    if (!result) report_exception(s, log, method->name);
    return result;
}

/* ------------------------------------------------------------ slave objects */
static int put_first_on_path(Slave *s, LogQueue *log) {
    PyObject *sys_path = PySys_GetObject("path"); /* borrowed */
    PyObject *entry = PyUnicode_DecodeFSDefault(s->resources);
    if (!sys_path || !PyList_Check(sys_path) || !entry) {
        Py_XDECREF(entry);
        if (PyErr_Occurred()) report_exception(s, log, "sys.path");
        else log_addf(log, LOG_ERROR, "%s: sys.path is not a list", s->name);
        return 0;
    }
    for (Py_ssize_t i = PyList_Size(sys_path) - 1; i >= 0; i--) { /* an existing entry moves to the front */
        int same = PyObject_RichCompareBool(PyList_GetItem(sys_path, i), entry, Py_EQ);
        if (same == 1) PySequence_DelItem(sys_path, i);
        PyErr_Clear();
    }
    int inserted = PyList_Insert(sys_path, 0, entry);
    Py_DECREF(entry);
    if (inserted != 0) report_exception(s, log, "sys.path");
    return inserted == 0;
}

/* Whether the class `base` is base_class of base_package or of one of its modules. */
static int is_base(Slave *s, PyObject *base) {
    PyObject *bmod = PyObject_GetAttrString(base, "__module__");
    PyObject *bname = PyObject_GetAttrString(base, "__name__");
    char *m = (bmod && PyUnicode_Check(bmod)) ? str_of(bmod) : NULL;
    char *n = (bname && PyUnicode_Check(bname)) ? str_of(bname) : NULL;
    size_t len = strlen(s->base_package);
    int yes = m && n && strncmp(m, s->base_package, len) == 0 && (m[len] == '\0' || m[len] == '.')
              && strcmp(n, s->base_class) == 0;
    free(m);
    free(n);
    Py_XDECREF(bmod);
    Py_XDECREF(bname);
    PyErr_Clear();
    return yes;
}

/* How far below the base class `cls` derives (0: not at all). */
static Py_ssize_t depth_below_base(Slave *s, PyObject *cls) {
    PyObject *mro = PyObject_GetAttrString(cls, "__mro__");
    Py_ssize_t n = (mro && PyTuple_Check(mro)) ? PyTuple_Size(mro) : 0;
    PyErr_Clear();
    Py_ssize_t depth = 0;
    for (Py_ssize_t i = 1; i < n && !depth; i++)
        if (is_base(s, PyTuple_GetItem(mro, i))) depth = i;
    Py_XDECREF(mro);
    return depth;
}

/* Import the module and take the most derived subclass of the base class it defines. NULL after queueing why. */
static PyObject *find_class(Slave *s, LogQueue *log) {
    PyObject *module = PyImport_ImportModule(s->module);
    if (!module) {
        char where[600];
        snprintf(where, sizeof where, "import %s", s->module);
        report_exception(s, log, where);
        return NULL;
    }
    PyObject *dict = PyModule_GetDict(module); /* borrowed */
    PyObject *key, *value, *best = NULL;
    Py_ssize_t pos = 0, best_depth = 0;
    while (dict && PyDict_Next(dict, &pos, &key, &value)) {
        if (!PyType_Check(value)) continue;
        PyObject *owner = PyObject_GetAttrString(value, "__module__");
        int here = owner && PyUnicode_Check(owner) && PyUnicode_CompareWithASCIIString(owner, s->module) == 0;
        Py_XDECREF(owner);
        PyErr_Clear();
        Py_ssize_t depth = here ? depth_below_base(s, value) : 0;
        if (depth > best_depth) {
            best = value;
            best_depth = depth;
        }
    }
    Py_XINCREF(best);
    Py_DECREF(module);
    if (!best)
        log_addf(log, LOG_ERROR, "%s: module %s defines no subclass of %s.%s", s->name, s->module, s->base_package,
                 s->base_class);
    return best;
}

/* A new slave object of s->cls. NULL after queueing why. */
static PyObject *new_object(Slave *s, LogQueue *log) {
    PyObject *resources = PyUnicode_DecodeFSDefault(s->resources);
    PyObject *kwargs = resources ? Py_BuildValue("{s:s,s:N,s:O,s:O}", "instance_name", s->name, "resources", resources,
                                                 "visible", s->visible ? Py_True : Py_False, "logger", Py_None)
                                 : NULL;
    PyObject *args = kwargs ? PyTuple_New(0) : NULL;
    PyObject *obj = args ? PyObject_Call(s->cls, args, kwargs) : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    if (!obj) report_exception(s, log, "creating the slave object");
    return obj;
}

static void vr_cache_clear(VrCache *k) {
    Py_CLEAR(k->tuple);
    free(k->vr);
    k->vr = NULL;
    k->n = 0;
}

/* The memory of s, whose Python objects are released (or cannot be: no interpreter). */
static void free_slave_memory(Slave *s) {
    free(s->name);
    free(s->resources);
    free(s->module);
    free(s->base_package);
    free(s->base_class);
    free(s->get_vrs.vr);
    free(s->set_vrs.vr);
    free(s->strings);
    free(s);
}

Slave *slave_open(const SlaveSpec *spec, LogQueue *log) {
    Slave *s = calloc(1, sizeof *s);
    if (s) {
        s->name = strdup(spec->instance_name);
        s->resources = strdup(spec->resources);
        s->module = strdup(spec->module);
        s->base_package = strdup(spec->base_package);
        s->base_class = strdup(spec->base_class);
        s->visible = spec->visible;
    }
    if (!s || !s->name || !s->resources || !s->module || !s->base_package || !s->base_class) {
        log_addf(log, LOG_ERROR, "%s: out of memory", spec->instance_name);
        if (s) free_slave_memory(s);
        return NULL;
    }
    pthread_once(&py_once, py_start);
    Gil g;
    if (!begin(s, &g, log)) {
        free_slave_memory(s);
        return NULL;
    }
    if (put_first_on_path(s, log) && (s->cls = find_class(s, log)) != NULL) s->obj = new_object(s, log);
    int ok = s->obj != NULL;
    if (!ok) Py_CLEAR(s->cls);
    end(s, &g, log);
    if (!ok) {
        free_slave_memory(s);
        return NULL;
    }
    return s;
}

void slave_close(Slave *s, LogQueue *log) {
    Gil g;
    if (gil_take(&g)) {
        drain(s, log);
        Py_CLEAR(s->obj);
        Py_CLEAR(s->cls);
        vr_cache_clear(&s->get_vrs);
        vr_cache_clear(&s->set_vrs);
        gil_give(&g);
    }
    free_slave_memory(s);
}

int slave_renew(Slave *s, LogQueue *log) {
    Gil g;
    if (!begin(s, &g, log)) return 0;
    drain(s, log);
    Py_CLEAR(s->obj);
    s->obj = new_object(s, log);
    int ok = s->obj != NULL;
    end(s, &g, log);
    return ok;
}

int slave_call(Slave *s, SlaveMethod *method, size_t nargs, const double args[], const int given[], int *truth,
               LogQueue *log) {
    return slave_call_fields(s, method, nargs, args, given, truth, 0, NULL, NULL, NULL, log);
}

/* The fields of a call's result (slave_call_fields). Needs the GIL; 0 with an exception set. */
static int read_fields(PyObject *result, size_t nfields, SlaveMethod fields[], double values[], int present[]) {
    for (size_t i = 0; i < nfields; i++) {
        PyObject *name = interned(&fields[i]);
        if (!name) return 0;
        PyObject *value = PyObject_GetAttr(result, name);
        present[i] = value != NULL && value != Py_None;
        values[i] = 0.0;
        if (!value) {
            if (!PyErr_ExceptionMatches(PyExc_AttributeError)) return 0;
            PyErr_Clear();
            continue;
        }
        if (present[i]) values[i] = PyFloat_AsDouble(value);
        Py_DECREF(value);
        if (values[i] == -1.0 && PyErr_Occurred()) return 0;
    }
    return 1;
}

int slave_call_fields(Slave *s, SlaveMethod *method, size_t nargs, const double args[], const int given[], int *truth,
                      size_t nfields, SlaveMethod fields[], double values[], int present[], LogQueue *log) {
    Gil g;
    if (!begin(s, &g, log)) return 0;
    PyObject *tuple = PyTuple_New((Py_ssize_t)nargs);
    for (size_t i = 0; tuple && i < nargs; i++) {
        PyObject *item = (!given || given[i]) ? PyFloat_FromDouble(args[i]) : Py_NewRef(Py_None);
        if (item) PyTuple_SetItem(tuple, (Py_ssize_t)i, item); /* steals item */
        else Py_CLEAR(tuple);
    }
    PyObject *result = call(s, method, tuple, log);
    int ok = result != NULL;
    if (ok && truth) {
        *truth = PyObject_IsTrue(result);
        if (*truth < 0) {
            char where[200];
            snprintf(where, sizeof where, "%s (truth value of its result)", method->name);
            report_exception(s, log, where);
            ok = 0;
        }
    }
    if (ok && !read_fields(result, nfields, fields, values, present)) {
        char where[200];
        snprintf(where, sizeof where, "%s (the fields of its result)", method->name);
        report_exception(s, log, where);
        ok = 0;
    }
    Py_XDECREF(result);
    end(s, &g, log);
    return ok;
}

/* ------------------------------------------------------------------- values */
/* The value references as a tuple of ints: the very object of the previous call through the same cache when they
 * are the same, so that a slave can key its per-block plans on the object. A new reference, or NULL. */
static PyObject *vr_tuple(VrCache *k, const uint32_t vr[], size_t nvr) {
    if (k->tuple && k->n == nvr && (nvr == 0 || memcmp(k->vr, vr, nvr * sizeof *vr) == 0))
        return Py_NewRef(k->tuple);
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
    uint32_t *copy = malloc(nvr ? nvr * sizeof *vr : 1);
    if (copy) {
        if (nvr) memcpy(copy, vr, nvr * sizeof *vr);
        free(k->vr);
        k->vr = copy;
        k->n = nvr;
        PyObject *old = k->tuple;
        k->tuple = Py_NewRef(t);
        Py_XDECREF(old);
    }
    return t;
}

/* Copy the strings of items (a list of str) into one block kept in s; their addresses into values. */
static int store_strings(Slave *s, PyObject *items, size_t n, const char **values) {
    size_t total = 0;
    for (size_t i = 0; i < n; i++) {
        PyObject *item = PyList_GetItem(items, (Py_ssize_t)i);
        Py_ssize_t len;
        if (!PyUnicode_Check(item)) {
            PyErr_Format(PyExc_TypeError, "a value is not a str: %R", item);
            return 0;
        }
        if (!PyUnicode_AsUTF8AndSize(item, &len)) return 0;
        total += (size_t)len + 1;
    }
    char *block = malloc(total ? total : 1);
    if (!block) {
        PyErr_NoMemory();
        return 0;
    }
    char *p = block;
    for (size_t i = 0; i < n; i++) {
        Py_ssize_t len;
        const char *u = PyUnicode_AsUTF8AndSize(PyList_GetItem(items, (Py_ssize_t)i), &len);
        memcpy(p, u, (size_t)len + 1);
        values[i] = p;
        p += len + 1;
    }
    free(s->strings);
    s->strings = block;
    return 1;
}

/* Convert the sequence result into values[0..n). 0 with an exception set. */
static int store_values(Slave *s, const char *method, PyObject *result, ValueType type, void *values, size_t n) {
    PyObject *items = as_list(result);
    if (!items) return 0;
    int ok = 1;
    if ((size_t)PyList_Size(items) != n) {
        PyErr_Format(PyExc_ValueError, "%s returned %zd values, expected %zu", method, PyList_Size(items), n);
        ok = 0;
    }
    if (ok && type == VALUE_STRING) ok = store_strings(s, items, n, values);
    for (size_t i = 0; ok && type != VALUE_STRING && i < n; i++) {
        PyObject *item = PyList_GetItem(items, (Py_ssize_t)i);
        if (type == VALUE_FLOAT64) {
            double v = PyFloat_AsDouble(item);
            ok = !(v == -1.0 && PyErr_Occurred());
            if (ok) ((double *)values)[i] = v;
        } else if (type == VALUE_INT32) {
            long v = PyLong_AsLong(item);
            ok = !(v == -1 && PyErr_Occurred());
            if (ok && (v < INT32_MIN || v > INT32_MAX)) {
                PyErr_Format(PyExc_OverflowError, "value %ld does not fit a 32-bit integer", v);
                ok = 0;
            }
            if (ok) ((int32_t *)values)[i] = (int32_t)v;
        } else {
            int v = PyObject_IsTrue(item);
            ok = v >= 0;
            if (ok) ((int *)values)[i] = v ? 1 : 0;
        }
    }
    Py_DECREF(items);
    return ok;
}

int slave_get(Slave *s, SlaveMethod *method, ValueType type, const uint32_t vr[], size_t nvr, void *values,
              size_t nvalues, LogQueue *log) {
    if (nvr == 0 && nvalues == 0) return 1;
    Gil g;
    if (!begin(s, &g, log)) return 0;
    PyObject *vrs = vr_tuple(&s->get_vrs, vr, nvr);
    PyObject *args = vrs ? PyTuple_Pack(1, vrs) : NULL;
    Py_XDECREF(vrs);
    PyObject *result = call(s, method, args, log);
    int ok = result && store_values(s, method->name, result, type, values, nvalues);
    if (result && !ok) report_exception(s, log, method->name);
    Py_XDECREF(result);
    end(s, &g, log);
    return ok;
}

/* A Python object of values[i]; NULL with an exception set. */
static PyObject *make_value(ValueType type, const void *values, size_t i) {
    switch (type) {
    case VALUE_FLOAT64: return PyFloat_FromDouble(((const double *)values)[i]);
    case VALUE_INT32: return PyLong_FromLong(((const int32_t *)values)[i]);
    case VALUE_INT_BOOLEAN: return PyBool_FromLong(((const int *)values)[i]);
    case VALUE_STRING: {
        const char *text = ((const char *const *)values)[i];
        if (!text) {
            PyErr_Format(PyExc_ValueError, "value[%zu] is NULL", i);
            return NULL;
        }
        return PyUnicode_FromString(text);
    }
    }
    PyErr_SetString(PyExc_SystemError, "unknown value type");
    return NULL;
}

int slave_set(Slave *s, SlaveMethod *method, ValueType type, const uint32_t vr[], size_t nvr, const void *values,
              size_t nvalues, LogQueue *log) {
    if (nvr == 0 && nvalues == 0) return 1;
    Gil g;
    if (!begin(s, &g, log)) return 0;
    PyObject *vrs = vr_tuple(&s->set_vrs, vr, nvr);
    PyObject *list = vrs ? PyList_New((Py_ssize_t)nvalues) : NULL;
    for (size_t i = 0; list && i < nvalues; i++) {
        PyObject *item = make_value(type, values, i);
        if (item) PyList_SetItem(list, (Py_ssize_t)i, item); /* steals item */
        else Py_CLEAR(list);
    }
    PyObject *args = list ? PyTuple_Pack(2, vrs, list) : NULL;
    Py_XDECREF(vrs);
    Py_XDECREF(list);
    PyObject *result = call(s, method, args, log);
    Py_XDECREF(result);
    end(s, &g, log);
    return result != NULL;
}

/* ---------------------------------------------------------------- FMU state */
/* Keep state (a new reference) in reuse, or in a new SlaveState. NULL: out of memory (state released). */
static SlaveState *keep_state(SlaveState *reuse, PyObject *state) {
    SlaveState *st = reuse ? reuse : calloc(1, sizeof *st);
    if (!st) {
        Py_DECREF(state);
        return NULL;
    }
    Py_XDECREF(st->state);
    Py_CLEAR(st->bytes);
    st->state = state;
    return st;
}

SlaveState *slave_state_save(Slave *s, SlaveMethod *method, SlaveState *reuse, LogQueue *log) {
    Gil g;
    if (!begin(s, &g, log)) return NULL;
    PyObject *state = call(s, method, PyTuple_New(0), log);
    SlaveState *st = state ? keep_state(reuse, state) : NULL;
    if (state && !st) log_addf(log, LOG_ERROR, "%s: %s: out of memory", s->name, method->name);
    end(s, &g, log);
    return st;
}

int slave_state_restore(Slave *s, SlaveMethod *method, const SlaveState *state, LogQueue *log) {
    Gil g;
    if (!begin(s, &g, log)) return 0;
    PyObject *result = call(s, method, PyTuple_Pack(1, state->state), log);
    Py_XDECREF(result);
    end(s, &g, log);
    return result != NULL;
}

int slave_state_bytes(Slave *s, SlaveMethod *method, SlaveState *state, const unsigned char **data, size_t *size,
                      LogQueue *log) {
    Gil g;
    if (!begin(s, &g, log)) return 0;
    if (!state->bytes) {
        PyObject *result = call(s, method, PyTuple_Pack(1, state->state), log);
        if (result) {
            state->bytes = PyBytes_Check(result) ? Py_NewRef(result) : PyBytes_FromObject(result);
            if (!state->bytes) report_exception(s, log, method->name);
            Py_DECREF(result);
        }
    }
    if (state->bytes) {
        *data = (const unsigned char *)PyBytes_AsString(state->bytes);
        *size = (size_t)PyBytes_Size(state->bytes);
    }
    int ok = state->bytes != NULL;
    end(s, &g, log);
    return ok;
}

SlaveState *slave_state_load(Slave *s, SlaveMethod *method, const unsigned char *data, size_t size,
                             SlaveState *reuse, LogQueue *log) {
    Gil g;
    if (!begin(s, &g, log)) return NULL;
    PyObject *bytes = PyBytes_FromStringAndSize((const char *)data, (Py_ssize_t)size);
    PyObject *state = call(s, method, bytes ? PyTuple_Pack(1, bytes) : NULL, log);
    Py_XDECREF(bytes);
    SlaveState *st = state ? keep_state(reuse, state) : NULL;
    if (state && !st) log_addf(log, LOG_ERROR, "%s: %s: out of memory", s->name, method->name);
    end(s, &g, log);
    return st;
}

void slave_state_free(SlaveState *state) {
    if (!state) return;
    Gil g;
    if (gil_take(&g)) { /* without an interpreter the objects cannot be released */
        Py_CLEAR(state->state);
        Py_CLEAR(state->bytes);
        gil_give(&g);
    }
    free(state);
}
