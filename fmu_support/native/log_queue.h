/*
 * log_queue.h: the messages an FMI call collects for the host's logger.
 *
 * The Python bridge and the FMI ABI layer queue messages while a call runs; the ABI layer
 * passes them to the host's logger at the end of the call (after the GIL is released).
 */
#ifndef CABLE_COSIM_LOG_QUEUE_H
#define CABLE_COSIM_LOG_QUEUE_H

#include <stddef.h>

/* A message's status: the values of fmi2Status and of fmi3Status. */
typedef enum { LOG_OK, LOG_WARNING, LOG_DISCARD, LOG_ERROR, LOG_FATAL } LogStatus;

typedef struct {
    LogStatus status;
    char *category; /* NULL: none given (the ABI layer names one after the status) */
    char *message;  /* plain text */
} LogEntry;

typedef struct {
    LogEntry *entries;
    size_t n, cap;
} LogQueue;

/* Queue a copy of category (NULL or "" for none) and message; out of memory drops the message. */
void log_add(LogQueue *q, LogStatus status, const char *category, const char *message);

/* Queue a printf-formatted message without a category. */
void log_addf(LogQueue *q, LogStatus status, const char *format, ...) __attribute__((format(printf, 3, 4)));

/* Move the queued messages out of q (q is empty afterwards): the caller frees them with log_free. */
LogQueue log_take(LogQueue *q);

void log_free(LogQueue *q);

#endif
