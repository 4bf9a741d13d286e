/*
 * A minimal FMI 2.0 master for tests/test_fmu.py: links with an FMU's sources/<name>_fmu.c and
 * drives its fmi2 functions without an importer's per-call overhead.
 *
 *   driver GUID long N T0 fmpy|sum   N doSteps from T0 with the communication points of fmpy
 *                                    (t_k = T0 + k h, step t_{k+1} - t_k) or of a master that
 *                                    sums t += h; prints "ok N t_N" or "refused k message"
 *   driver GUID call T S             one doStep(T, S) after setupExperiment(0): "ok" or "refused"
 *   driver GUID lifetime             the instance name and the callbacks in heap blocks that the
 *                                    master frees right after fmi2Instantiate, then calls that log;
 *                                    under valgrind it shows whether the FMU kept pointers to them
 *
 * Exit 0 when the run went as printed, 1 on a usage error or a failed call that should not fail.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/** The environment of the logger: the last message. */
typedef struct {
    char last[512];
    int count;
} env_t;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    env_t *e = (env_t *)env;
    (void)status;
    if (e != NULL) { /* reads every string it gets: valgrind sees a freed one */
        (void)snprintf(e->last, sizeof e->last, "%s [%s, %s]", message, name, category);
        e->count += 1;
    }
}

static void *alloc(size_t n, size_t size)
{
    return calloc(n, size);
}

static void release(void *p)
{
    free(p);
}

static fmi2Component start(const char *guid, const fmi2CallbackFunctions *cb, double t0)
{
    fmi2Component c = fmi2Instantiate("driver", fmi2CoSimulation, guid, "", cb, fmi2False, fmi2False);
    if (c == NULL) {
        return NULL;
    }
    if (fmi2SetupExperiment(c, fmi2False, 0.0, t0, fmi2False, 0.0) != fmi2OK
        || fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK) {
        fmi2FreeInstance(c);
        return NULL;
    }
    return c;
}

static int run_long(const char *guid, long long n, double t0, double h, int fmpy)
{
    env_t env = {{0}, 0};
    fmi2CallbackFunctions cb = {logger, alloc, release, NULL, NULL};
    const fmi2ValueReference vr[2] = {0u, 1u};
    double t = t0;
    long long k;
    fmi2Component c;
    cb.componentEnvironment = &env;
    c = start(guid, &cb, t0);
    if (c == NULL) {
        printf("cannot start: %s\n", env.last);
        return 1;
    }
    for (k = 0; k < n; ++k) {
        double y[2];
        double next = fmpy ? t0 + (double)(k + 1) * h : t + h;
        y[0] = 1e-3 * (double)(k % 7);
        y[1] = -1e-3 * (double)(k % 5);
        if (fmi2SetReal(c, vr, 2u, y) != fmi2OK
            || fmi2DoStep(c, t, fmpy ? next - t : h, fmi2True) != fmi2OK) {
            printf("refused %lld %s\n", k, env.last);
            fmi2FreeInstance(c);
            return 0;
        }
        t = next;
    }
    {
        fmi2Real last = 0.0;
        (void)fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &last);
        printf("ok %lld %.17g\n", n, last);
    }
    fmi2FreeInstance(c);
    return 0;
}

static int run_call(const char *guid, double t, double s)
{
    env_t env = {{0}, 0};
    fmi2CallbackFunctions cb = {logger, alloc, release, NULL, NULL};
    fmi2Component c;
    fmi2Status st;
    cb.componentEnvironment = &env;
    c = start(guid, &cb, 0.0);
    if (c == NULL) {
        printf("cannot start: %s\n", env.last);
        return 1;
    }
    st = fmi2DoStep(c, t, s, fmi2True);
    if (st == fmi2OK) {
        printf("ok\n");
    } else {
        printf("refused %d %s\n", (int)st, env.last);
    }
    fmi2FreeInstance(c);
    return 0;
}

static int run_lifetime(const char *guid)
{
    const char *who = "instance-name-in-a-heap-block";
    char *name = (char *)malloc(strlen(who) + 1u);
    fmi2CallbackFunctions *cb = (fmi2CallbackFunctions *)malloc(sizeof *cb);
    env_t env = {{0}, 0}; /* the environment lives as long as the instances (FMI 2.0) */
    fmi2Component a;
    fmi2Component b;
    const fmi2ValueReference u1 = 10u;
    fmi2Real u = 0.0;
    int bad = 0;
    if (name == NULL || cb == NULL) {
        return 1;
    }
    memcpy(name, who, strlen(who) + 1u);
    cb->logger = logger;
    cb->allocateMemory = alloc;
    cb->freeMemory = release;
    cb->stepFinished = NULL;
    cb->componentEnvironment = &env;
    a = fmi2Instantiate(name, fmi2CoSimulation, guid, "", cb, fmi2False, fmi2True);
    b = fmi2Instantiate(name, fmi2CoSimulation, guid, "", cb, fmi2False, fmi2True);
    /* the master's name and callback blocks go away: the FMU must have copied what it needs */
    free(name);
    free(cb);
    if (a == NULL || b == NULL) {
        return 1;
    }
    fmi2FreeInstance(b); /* one instance freed, the other one goes on */
    bad |= fmi2SetupExperiment(a, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK;
    bad |= fmi2EnterInitializationMode(a) != fmi2OK || fmi2ExitInitializationMode(a) != fmi2OK;
    bad |= fmi2DoStep(a, 0.0, 1e300, fmi2True) != fmi2Error; /* logged through the copied callbacks */
    bad |= fmi2Reset(a) != fmi2OK;
    bad |= fmi2SetupExperiment(a, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK;
    bad |= fmi2EnterInitializationMode(a) != fmi2OK || fmi2ExitInitializationMode(a) != fmi2OK;
    bad |= fmi2DoStep(a, 0.0, 1e-5, fmi2True) != fmi2OK;
    bad |= fmi2GetReal(a, &u1, 1u, &u) != fmi2OK;
    bad |= fmi2Terminate(a) != fmi2OK;
    fmi2FreeInstance(a);
    bad |= env.count != 1 || strstr(env.last, "1e+300") == NULL;
    printf("%s %d %s\n", bad ? "failed" : "ok", env.count, env.last);
    return bad;
}

int main(int argc, char **argv)
{
    if (argc == 7 && strcmp(argv[2], "long") == 0) {
        return run_long(argv[1], atoll(argv[3]), atof(argv[4]), atof(argv[5]), strcmp(argv[6], "fmpy") == 0);
    }
    if (argc == 5 && strcmp(argv[2], "call") == 0) {
        return run_call(argv[1], atof(argv[3]), atof(argv[4]));
    }
    if (argc == 3 && strcmp(argv[2], "lifetime") == 0) {
        return run_lifetime(argv[1]);
    }
    fprintf(stderr, "usage: driver GUID long N T0 H fmpy|sum | call T S | lifetime\n");
    return 1;
}
