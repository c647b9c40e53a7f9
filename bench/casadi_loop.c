/* Benchmark driver for CasADi's own generated C of NAME_control (Function.generate): same state
 * table and timing as control_loop.c. Build with -DHAND=... -include the generated header. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define FN CAT(HAND, _control)
#define FN_WORK CAT(HAND, _control_work)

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
    double *states, *refs, params[64], tau[64], sink = 0, best = 1e30;
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    const casadi_real **arg;
    casadi_real **res, *w;
    casadi_int *iw;
    FILE *f = fopen(argv[1], "r");
    if (argc < 3 || !f) return 2;
    iters = atol(argv[2]);
    if (fscanf(f, "%d %d %d", &nstates, &nstate, &nparam) != 3) return 2;
    states = malloc(sizeof(double) * nstates * nstate);
    refs = malloc(sizeof(double) * nstates * 9);
    for (k = 0; k < nparam; ++k) if (fscanf(f, "%lf", &params[k]) != 1) return 2;
    for (k = 0; k < nstates * nstate; ++k) if (fscanf(f, "%lf", &states[k]) != 1) return 2;
    for (k = 0; k < nstates * 9; ++k) if (fscanf(f, "%lf", &refs[k]) != 1) return 2;
    FN_WORK(&sz_arg, &sz_res, &sz_iw, &sz_w);
    arg = malloc(sizeof(*arg) * (sz_arg + 3));
    res = malloc(sizeof(*res) * (sz_res + 1));
    iw = malloc(sizeof(*iw) * (sz_iw + 1));
    w = malloc(sizeof(*w) * (sz_w + 1));
    for (rep = 0; rep < 7; ++rep) {
        double t0 = now(), dt;
        for (i = 0; i < iters; ++i) {
            const int s = (int)(i % nstates);
            arg[0] = states + s * nstate;
            arg[1] = refs + s * 9;
            arg[2] = params;
            res[0] = tau;
            if (FN(arg, res, iw, w, 0) != 0) return 3;
            sink += tau[0];
        }
        dt = (now() - t0) / iters * 1e9;
        if (dt < best) best = dt;
    }
    printf("%.3f %g\n", best, sink);
    return 0;
}
