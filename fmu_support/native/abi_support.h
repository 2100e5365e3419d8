/*
 * abi_support.h: what the FMI 2.0 and FMI 3.0 ABI layers share. No FMI type appears here.
 *
 * - the state table: each FMI call's allowed states as a set of bits, looked up once per function;
 * - messages: the category a status logs under, a copy with one character doubled (the FMI 2.0
 *   logger's '%', the FMI 3.0 logger's '#'), an error message "<instance name>: <text>";
 * - the resources folder from what the importer passes (a file: URI or a path);
 * - little-endian integers of the serialized FMU states.
 */
#ifndef CABLE_COSIM_ABI_SUPPORT_H
#define CABLE_COSIM_ABI_SUPPORT_H

#include <stdarg.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "log_queue.h"

typedef struct {
    const char *function;
    unsigned allowed; /* a set of state bits */
} StateRule;

/* The allowed states of `function` in table[0..n) (0: no row), found once and kept in *cache. */
unsigned state_rule(const StateRule table[], size_t n, const char *function, atomic_uint *cache);

/* "a or b or c": the names of the states in `states`, names[i] naming bit i (n bits). */
const char *states_text(unsigned states, const char *const names[], size_t n, char *buf, size_t size);

/* The category of a message with this status and none of its own: logStatus<Status>, or logAll for OK. */
const char *default_category(LogStatus status);

/* A copy of s with every ch doubled (NULL: out of memory). */
char *double_char(const char *s, char ch);

/* Queue "<name>: <text>" (just the text when name is empty) as an error without a category. */
void queue_named_error(LogQueue *log, const char *name, const char *format, va_list args)
    __attribute__((format(printf, 3, 0)));

/* The local path of a resources folder: a file: URI (file:///p, file://localhost/p, file:/p) percent-decoded,
 * or, when plain_path, any other string as it is; without the trailing '/'. NULL: not such a URI, or out of memory. */
char *resources_folder(const char *location, int plain_path);

void put_u32(unsigned char *p, uint32_t v);
void put_u64(unsigned char *p, uint64_t v);
uint32_t get_u32(const unsigned char *p);
uint64_t get_u64(const unsigned char *p);

#endif
