/*
 * Example firmware: evaluates the generated controller HAND_control (float build) on a table of
 * states recorded from a host simulation -- or HAND_estimate then HAND_control, see RG_MEASURE --
 * and reports the torques to the host through ARM
 * semihosting, as hexadecimal IEEE-754 bit patterns (exact, and no printf: nothing links
 * malloc). Build with -DHAND=<name> and the generated <name>.h/.c plus samples.h beside it.
 */
#include <stdint.h>

#include "semihost.h"
#include "samples.h" /* RG_NSAMPLES, rg_states, rg_refs, rg_params (written by rollgen firmware) */

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define CONTROL CAT(HAND, _control)
#define CONTROL_WARM CAT(HAND, _control_warm)
#define ESTIMATE CAT(HAND, _estimate)

/* What the marked region measures: RG_MEASURE 0 (default) the control law on the recorded state;
 * 1 the state estimate from the joint readings (q, qdot of the sample, the previous sample's state
 * as prev): its torques are those of the control law on it, computed outside the region; 2 one
 * sampled-loop iteration, estimate then control; 4 the warm-started control law
 * (HAND_control_warm), its warm array left by a call at the previous 1 kHz sample (rg_prev,
 * rg_prev_refs) outside the region, as in a control loop. */
#ifndef RG_MEASURE
#define RG_MEASURE 0
#endif

/* Markers around each call: the instruction-counting QEMU plugin starts and stops on them. */
__attribute__((noinline)) void rg_mark_begin(void) { __asm__ volatile(""); }
__attribute__((noinline)) void rg_mark_end(void) { __asm__ volatile(""); }

int main(void)
{
    int k, i, failures = 0;
    char line[4 + 9 * RG_NQ + 2]; /* "sNN" (the status, 0-99), then " xxxxxxxx" per torque, newline, NUL */
    for (k = 0; k < RG_NSAMPLES; ++k) {
        rg_real tau[RG_NQ];
        int status, n = 0;
#if RG_MEASURE == 0
        rg_mark_begin();
        status = CONTROL(rg_states[k], rg_refs[k], rg_params, tau);
        rg_mark_end();
#elif RG_MEASURE == 4
        rg_real warm[RG_NWARM] = {0};
        (void)CONTROL_WARM(rg_prev[k], rg_prev_refs[k], rg_params, tau, warm, 0);
        rg_mark_begin();
        status = CONTROL_WARM(rg_states[k], rg_refs[k], rg_params, tau, warm, 0);
        rg_mark_end();
#else
        rg_real est[RG_NSTATE];
        const rg_real *x = rg_states[k];
        rg_mark_begin();
        status = ESTIMATE(x + RG_Q_OFFSET, x + RG_QDOT_OFFSET, 0, rg_prev[k], RG_DT, rg_params, est);
#if RG_MEASURE == 2
        if (status == 0) status = CONTROL(est, rg_refs[k], rg_params, tau);
        rg_mark_end();
#else
        rg_mark_end();
        if (status == 0) status = CONTROL(est, rg_refs[k], rg_params, tau);
#endif
#endif
        if (status != 0) ++failures;
        line[n++] = 's';
        if (status < 0 || status > 99) status = 99;
        if (status >= 10) line[n++] = (char)('0' + status / 10);
        line[n++] = (char)('0' + status % 10);
        for (i = 0; i < RG_NQ; ++i) {
            union { float f; uint32_t u; } bits;
            bits.f = tau[i];
            line[n++] = ' ';
            semihost_hex(bits.u, line + n);
            n += 8;
        }
        line[n++] = '\n';
        line[n] = 0;
        semihost_write(line);
    }
    /* an empty marked region: the counting overhead to subtract */
    rg_mark_begin();
    rg_mark_end();
    return failures;
}
