/* fmu_resources.c: what the library reads from an FMU's resources folder (fmu_resources.h). */
#define _POSIX_C_SOURCE 200809L
#include "fmu_resources.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#define MAX_FILE_SIZE 65536 /* both files are a few lines */

static int fail(char *error, size_t size, const char *format, ...) __attribute__((format(printf, 3, 4)));

static int fail(char *error, size_t size, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(error, size, format, args);
    va_end(args);
    return 0;
}

/* The text of the file at path (NUL-terminated), or NULL with the reason in error. */
static char *read_text(const char *path, char *error, size_t size) {
    FILE *f = fopen(path, "rb");
    if (!f) {
        fail(error, size, "%s is missing or unreadable (%s)", path, strerror(errno));
        return NULL;
    }
    char *text = malloc(MAX_FILE_SIZE + 1);
    size_t n = text ? fread(text, 1, MAX_FILE_SIZE + 1, f) : 0;
    int read_error = ferror(f);
    fclose(f);
    const char *problem = !text ? "out of memory" : read_error ? "read error"
                          : n > MAX_FILE_SIZE ? "larger than 64 KiB" : memchr(text, '\0', n) ? "contains a NUL byte" : NULL;
    if (problem) {
        fail(error, size, "%s: %s", path, problem);
        free(text);
        return NULL;
    }
    text[n] = '\0';
    return text;
}

enum { KEY_TOKEN, KEY_MODEL_IDENTIFIER, KEY_CAN_STATE, KEY_CAN_SERIALIZE, KEY_HAS_EVENT_MODE, N_KEYS };

static int boolean(const char *value, int *out) {
    if (strcmp(value, "true") == 0) *out = 1;
    else if (strcmp(value, "false") == 0) *out = 0;
    else return 0;
    return 1;
}

/* Store the value of key k (named name) into r. */
static int store(FmuResources *r, int k, const char *name, const char *value, const char *where, char *error,
                 size_t size) {
    if (k == KEY_CAN_STATE || k == KEY_CAN_SERIALIZE || k == KEY_HAS_EVENT_MODE) {
        int *flag = k == KEY_CAN_STATE ? &r->can_get_and_set_state
                    : k == KEY_CAN_SERIALIZE ? &r->can_serialize_state : &r->has_event_mode;
        return boolean(value, flag) ? 1 : fail(error, size, "%s: %s is '%s', expected true or false", where, name,
                                               value);
    }
    if (!*value) return fail(error, size, "%s: %s is empty", where, name);
    char **text = k == KEY_TOKEN ? &r->token : &r->model_identifier;
    *text = strdup(value);
    return *text ? 1 : fail(error, size, "%s: out of memory", where);
}

/* Parse the text of cable_cosim_fmu.txt (modified in place) into r. */
static int parse_fmu_file(char *text, const char *path, const ResourceKeys *keys, FmuResources *r, char *error,
                          size_t size) {
    const char *const KEYS[N_KEYS] = {keys->token, "modelIdentifier", keys->can_state, keys->can_serialize,
                                      keys->has_event_mode};
    int seen[N_KEYS] = {0};
    int line = 0;
    for (char *p = text; *p;) {
        char *key = p;
        size_t len = strcspn(p, "\n");
        p += len + (p[len] == '\n');
        key[len] = '\0';
        if (len > 0 && key[len - 1] == '\r') key[len - 1] = '\0';
        line++;
        if (*key == '\0' || *key == '#') continue;
        char where[4200];
        snprintf(where, sizeof where, "%s: line %d", path, line);
        char *eq = strchr(key, '=');
        if (!eq || eq == key) return fail(error, size, "%s: expected key=value", where);
        *eq = '\0';
        int k = 0;
        while (k < N_KEYS && !(KEYS[k] && strcmp(key, KEYS[k]) == 0)) k++;
        if (k == N_KEYS) continue; /* a key this library does not need */
        if (seen[k]++) return fail(error, size, "%s: %s is given twice", where, key);
        if (!store(r, k, KEYS[k], eq + 1, where, error, size)) return 0;
    }
    for (int k = 0; k < N_KEYS; k++)
        if (KEYS[k] && !seen[k]) return fail(error, size, "%s: no %s", path, KEYS[k]);
    r->can_serialize_state = r->can_serialize_state && r->can_get_and_set_state;
    return 1;
}

/* The first word of slavemodule.txt. */
static int parse_module_file(const char *text, const char *path, FmuResources *r, char *error, size_t size) {
    const char *p = text + strspn(text, " \t\r\n");
    size_t n = strcspn(p, " \t\r\n");
    if (n == 0) return fail(error, size, "%s is empty", path);
    r->slave_module = strndup(p, n);
    return r->slave_module ? 1 : fail(error, size, "%s: out of memory", path);
}

int fmu_resources_read(const char *folder, const ResourceKeys *keys, FmuResources *out, char *error, size_t size) {
    struct stat st;
    if (stat(folder, &st) != 0 || !S_ISDIR(st.st_mode))
        return fail(error, size, "the resources folder %s does not exist", folder);
    char fmu_path[4096], module_path[4096];
    if (snprintf(fmu_path, sizeof fmu_path, "%s/%s", folder, FMU_RESOURCE_FILE) >= (int)sizeof fmu_path
        || snprintf(module_path, sizeof module_path, "%s/slavemodule.txt", folder) >= (int)sizeof module_path)
        return fail(error, size, "the resources folder's path is too long: %s", folder);
    FmuResources r = {0};
    char *text = read_text(fmu_path, error, size);
    int ok = text && parse_fmu_file(text, fmu_path, keys, &r, error, size);
    free(text);
    text = ok ? read_text(module_path, error, size) : NULL;
    ok = text && parse_module_file(text, module_path, &r, error, size);
    free(text);
    if (!ok) {
        fmu_resources_free(&r);
        return 0;
    }
    *out = r;
    return 1;
}

void fmu_resources_free(FmuResources *r) {
    free(r->token);
    free(r->model_identifier);
    free(r->slave_module);
    r->token = r->model_identifier = r->slave_module = NULL;
}
