/* abi_support.c: what the FMI 2.0 and FMI 3.0 ABI layers share (abi_support.h). */
#define _POSIX_C_SOURCE 200809L
#include "abi_support.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

unsigned state_rule(const StateRule table[], size_t n, const char *function, atomic_uint *cache) {
    unsigned states = atomic_load_explicit(cache, memory_order_relaxed);
    if (states) return states;
    for (size_t i = 0; i < n; i++)
        if (strcmp(table[i].function, function) == 0) states = table[i].allowed;
    atomic_store_explicit(cache, states, memory_order_relaxed);
    return states;
}

const char *states_text(unsigned states, const char *const names[], size_t n, char *buf, size_t size) {
    buf[0] = '\0';
    for (size_t i = 0; i < n; i++) {
        size_t len = strlen(buf);
        if (states & (1u << i)) snprintf(buf + len, size - len, "%s%s", len ? " or " : "", names[i]);
    }
    return buf;
}

const char *default_category(LogStatus status) {
    switch (status) {
    case LOG_WARNING: return "logStatusWarning";
    case LOG_DISCARD: return "logStatusDiscard";
    case LOG_ERROR: return "logStatusError";
    case LOG_FATAL: return "logStatusFatal";
    default: return "logAll";
    }
}

char *double_char(const char *s, char ch) {
    size_t n = strlen(s) + 1;
    for (const char *p = s; *p; p++) n += *p == ch;
    char *out = malloc(n);
    if (!out) return NULL;
    char *q = out;
    for (const char *p = s; *p; p++) {
        *q++ = *p;
        if (*p == ch) *q++ = ch;
    }
    *q = '\0';
    return out;
}

void queue_named_error(LogQueue *log, const char *name, const char *format, va_list args) {
    char text[4096];
    vsnprintf(text, sizeof text, format, args);
    log_addf(log, LOG_ERROR, "%s%s%s", name, *name ? ": " : "", text);
}

static int hexval(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

char *resources_folder(const char *location, int plain_path) {
    const char *p;
    int uri = 1;
    if (strncmp(location, "file://localhost/", 17) == 0) p = location + 16;
    else if (strncmp(location, "file:///", 8) == 0) p = location + 7;
    else if (strncmp(location, "file:/", 6) == 0 && location[6] != '/') p = location + 5;
    else if (plain_path) p = location, uri = 0;
    else return NULL;
    char *out = malloc(strlen(p) + 1);
    if (!out) return NULL;
    char *q = out;
    while (*p) {
        if (uri && *p == '%' && hexval(p[1]) >= 0 && hexval(p[2]) >= 0) {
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

void put_u32(unsigned char *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}

void put_u64(unsigned char *p, uint64_t v) {
    for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}

uint32_t get_u32(const unsigned char *p) {
    uint32_t v = 0;
    for (int i = 0; i < 4; i++) v |= (uint32_t)p[i] << (8 * i);
    return v;
}

uint64_t get_u64(const unsigned char *p) {
    uint64_t v = 0;
    for (int i = 0; i < 8; i++) v |= (uint64_t)p[i] << (8 * i);
    return v;
}
