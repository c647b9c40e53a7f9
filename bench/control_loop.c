/* Benchmark driver: ns per call of NAME_control over a table of states (built by bench/run.py
 * with -DHAND=... -include HAND.h). Prints the best of several repetitions. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define FN CAT(HAND, _control)
typedef CAT(HAND, _real) real;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv)
{
    int nstates, nstate, nparam, k, rep;
    long iters, i;
    real *states, *refs, params[64], tau[64], sink = 0;
    double best = 1e30;
    FILE *f = fopen(argv[1], "r");
    if (argc < 3 || !f) return 2;
    iters = atol(argv[2]);
    if (fscanf(f, "%d %d %d", &nstates, &nstate, &nparam) != 3) return 2;
    states = malloc(sizeof(real) * nstates * nstate);
    refs = malloc(sizeof(real) * nstates * 9);
    for (k = 0; k < nparam; ++k) { double v; if (fscanf(f, "%lf", &v) != 1) return 2; params[k] = (real)v; }
    for (k = 0; k < nstates * nstate; ++k) { double v; if (fscanf(f, "%lf", &v) != 1) return 2; states[k] = (real)v; }
    for (k = 0; k < nstates * 9; ++k) { double v; if (fscanf(f, "%lf", &v) != 1) return 2; refs[k] = (real)v; }
    for (rep = 0; rep < 7; ++rep) {
        double t0 = now(), dt;
        for (i = 0; i < iters; ++i) {
            const int s = (int)(i % nstates);
            if (FN(states + s * nstate, refs + s * 9, params, tau) != 0) return 3;
            sink += tau[0];
        }
        dt = (now() - t0) / iters * 1e9;
        if (dt < best) best = dt;
    }
    printf("%.3f %g\n", best, (double)sink);
    return 0;
}
