/* An mtpilco system plugin written in C: a mass on a spring with viscous damping, pushed by
 * a force u, state [position, velocity], integrated by RK4 (10 substeps per 0.1 s control
 * period, zero-order hold). It lays out the v2 table as mtpilco_core::dynamic::SystemTableV2
 * documents (the version, the table's own size, then the fields); no header of mtpilco is
 * needed. (-DMTPILCO_TABLE_SIZE=N declares another size: the tests check that a table
 * shorter than version 2's is refused.)
 *
 * Build: cc -shared -fPIC -O2 -o libspring_mass.so spring_mass.c
 * Config (JSON, flat numbers): {"mass": 1.0, "stiffness": 2.0, "damping": 0.4}; a key not
 * given keeps its default, an unknown key is refused. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ANCHOR: table */
typedef struct {
    uint32_t api_version;
    uint32_t table_size;
    const char *name;
    size_t state_dim;
    size_t control_dim;
    double dt;
    const double *u_max;
    void *(*create)(const char *config, char *err, size_t err_len);
    void (*destroy)(void *instance);
    int32_t (*reset)(void *instance, uint64_t seed, double *x0);
    int32_t (*step)(void *instance, const double *u, double *x);
} SystemTableV2;
/* ANCHOR_END: table */

typedef struct {
    double mass, stiffness, damping;
    double x[2];
} SpringMass;

static const double U_MAX[1] = {3.0};
static const double DT = 0.1;
static const int SUBSTEPS = 10;

static void fail(char *err, size_t len, const char *msg) {
    if (err != NULL && len > 0) {
        snprintf(err, len, "%s", msg);
    }
}

/* Reads the flat JSON object of numbers: {"key": value, ...}. */
static int parse_config(const char *text, SpringMass *s, char *err, size_t len) {
    const char *p = strchr(text, '{');
    if (p == NULL) {
        fail(err, len, "the config is not a JSON object");
        return -1;
    }
    p++;
    for (;;) {
        while (*p == ' ' || *p == '\n' || *p == '\t' || *p == '\r' || *p == ',') p++;
        if (*p == '}') return 0;
        char key[32];
        int used = 0;
        double value;
        if (sscanf(p, " \"%31[^\"]\" : %lf%n", key, &value, &used) != 2) {
            fail(err, len, "the config must be an object of numbers");
            return -1;
        }
        p += used;
        if (strcmp(key, "mass") == 0) s->mass = value;
        else if (strcmp(key, "stiffness") == 0) s->stiffness = value;
        else if (strcmp(key, "damping") == 0) s->damping = value;
        else {
            char msg[96];
            snprintf(msg, sizeof msg, "unknown key `%s` (mass, stiffness, damping)", key);
            fail(err, len, msg);
            return -1;
        }
    }
}

/* ANCHOR: create */
static void *create(const char *config, char *err, size_t len) {
    SpringMass *s = calloc(1, sizeof *s);
    if (s == NULL) {
        fail(err, len, "out of memory");
        return NULL;
    }
    s->mass = 1.0;
    s->stiffness = 2.0;
    s->damping = 0.4;
    if (parse_config(config, s, err, len) != 0) {
        free(s);
        return NULL;
    }
    if (!(s->mass > 0.0 && s->stiffness >= 0.0 && s->damping >= 0.0)) {
        fail(err, len, "mass must be > 0, stiffness and damping >= 0");
        free(s);
        return NULL;
    }
    return s;
}
/* ANCHOR_END: create */

static void destroy(void *instance) { free(instance); }

/* ANCHOR: dynamics */
static int32_t reset(void *instance, uint64_t seed, double *x0) {
    (void)seed; /* every trial starts at rest at 0 */
    SpringMass *s = instance;
    s->x[0] = 0.0;
    s->x[1] = 0.0;
    memcpy(x0, s->x, sizeof s->x);
    return 0;
}

static void derivative(const SpringMass *s, const double x[2], double u, double dx[2]) {
    dx[0] = x[1];
    dx[1] = (u - s->stiffness * x[0] - s->damping * x[1]) / s->mass;
}

static int32_t step(void *instance, const double *u, double *x) {
    SpringMass *s = instance;
    double h = DT / SUBSTEPS;
    for (int i = 0; i < SUBSTEPS; i++) {
        double k1[2], k2[2], k3[2], k4[2], t[2];
        derivative(s, s->x, u[0], k1);
        for (int j = 0; j < 2; j++) t[j] = s->x[j] + 0.5 * h * k1[j];
        derivative(s, t, u[0], k2);
        for (int j = 0; j < 2; j++) t[j] = s->x[j] + 0.5 * h * k2[j];
        derivative(s, t, u[0], k3);
        for (int j = 0; j < 2; j++) t[j] = s->x[j] + h * k3[j];
        derivative(s, t, u[0], k4);
        for (int j = 0; j < 2; j++) s->x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
    }
    memcpy(x, s->x, sizeof s->x);
    return 0;
}
/* ANCHOR_END: dynamics */

#ifndef MTPILCO_TABLE_SIZE
#define MTPILCO_TABLE_SIZE sizeof(SystemTableV2)
#endif

/* ANCHOR: export */
static const SystemTableV2 TABLE = {2, MTPILCO_TABLE_SIZE, "spring-mass", 2, 1, 0.1, U_MAX, create, destroy, reset, step};

const SystemTableV2 *mtpilco_system_v2(void) { return &TABLE; }
/* ANCHOR_END: export */
