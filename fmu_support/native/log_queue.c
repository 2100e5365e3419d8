/* log_queue.c: the messages an FMI call collects for the host's logger (log_queue.h). */
#define _POSIX_C_SOURCE 200809L
#include "log_queue.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void log_add(LogQueue *q, LogStatus status, const char *category, const char *message) {
    if (q->n == q->cap) {
        size_t cap = q->cap ? 2 * q->cap : 8;
        LogEntry *grown = realloc(q->entries, cap * sizeof *grown);
        if (!grown) return;
        q->entries = grown;
        q->cap = cap;
    }
    LogEntry *e = &q->entries[q->n];
    e->status = status;
    e->category = (category && *category) ? strdup(category) : NULL;
    e->message = strdup(message ? message : "");
    if (!e->message || (category && *category && !e->category)) {
        free(e->category);
        free(e->message);
        return;
    }
    q->n++;
}

void log_addf(LogQueue *q, LogStatus status, const char *format, ...) {
    char text[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    log_add(q, status, NULL, text);
}

LogQueue log_take(LogQueue *q) {
    LogQueue taken = *q;
    q->entries = NULL;
    q->n = q->cap = 0;
    return taken;
}

void log_free(LogQueue *q) {
    for (size_t i = 0; i < q->n; i++) {
        free(q->entries[i].category);
        free(q->entries[i].message);
    }
    free(q->entries);
    q->entries = NULL;
    q->n = q->cap = 0;
}
