/* Benchmark driver: ns per call of NAME_control over a table of states written by bench/run.py.
 * Built with -DHAND=<name> and -include <the header>: rollgen's NAME.h, or with -DCASADI_API the
 * header of CasADi's own generated C of the same Function; with -DWARM=<NAME_NWARM>,
 * NAME_control_warm, the states taken in order with one warm array (a control loop: the table
 * is then consecutive samples of a motion). Prints the best of 7 repetitions. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define FN CAT(HAND, _control)
#define FN_WARM CAT(HAND, _control_warm)

#ifdef CASADI_API
typedef casadi_real real;
#else
typedef CAT(HAND, _real) real;
#endif

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static real *read_table(FILE *f, int n)
{
    real *v = malloc(sizeof(real) * (n > 0 ? n : 1));
    int k;
    for (k = 0; k < n; ++k) {
        double x;
        if (fscanf(f, "%lf", &x) != 1) exit(2);
        v[k] = (real)x;
    }
    return v;
}

int main(int argc, char **argv)
{
    int nstates, nstate, nparam, nref, rep;
    long iters, i;
    real *states, *refs, *params, tau[64], sink = 0;
#ifdef WARM
    real warm[WARM];
    int k;
#endif
    double best = 1e30;
    FILE *f;
#ifdef CASADI_API
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    const casadi_real *arg[8];
    casadi_real *res[8], *w;
    casadi_int *iw;
#endif
    if (argc < 3 || !(f = fopen(argv[1], "r"))) return 2;
    iters = atol(argv[2]);
    if (fscanf(f, "%d %d %d %d", &nstates, &nstate, &nparam, &nref) != 4) return 2;
    params = read_table(f, nparam);
    states = read_table(f, nstates * nstate);
    refs = read_table(f, nstates * nref);
#ifdef CASADI_API
    CAT(FN, _work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
    iw = malloc(sizeof(*iw) * (sz_iw + 1));
    w = malloc(sizeof(*w) * (sz_w + 1));
    if (sz_arg > 8 || sz_res > 8) return 2;
#endif
    for (rep = 0; rep < 7; ++rep) {
        double t0, dt;
#ifdef WARM
        for (k = 0; k < WARM; ++k) warm[k] = 0; /* no solution yet */
#endif
        t0 = now();
        for (i = 0; i < iters; ++i) {
            const int s = (int)(i % nstates);
#ifdef CASADI_API
            arg[0] = states + s * nstate;
            arg[1] = refs + s * nref;
            arg[2] = params;
            res[0] = tau;
            if (FN(arg, res, iw, w, 0) != 0) return 3;
#elif defined(WARM)
            if (FN_WARM(states + s * nstate, refs + s * nref, params, tau, warm, NULL) != 0) return 3;
#else
            if (FN(states + s * nstate, refs + s * nref, params, tau) != 0) return 3;
#endif
            sink += tau[0];
        }
        dt = (now() - t0) / (iters > 0 ? iters : 1) * 1e9;
        if (dt < best) best = dt;
    }
    printf("%.3f %g\n", best, (double)sink);
    return 0;
}
