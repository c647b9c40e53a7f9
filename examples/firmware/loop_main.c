/*
 * Example firmware: the 1 kHz control loop of a hand, in the system timer's interrupt.
 *
 * SysTick, clocked by the processor clock (25 MHz on QEMU's mps2-an386), interrupts every
 * millisecond, and its handler runs one loop iteration:
 *   1. read the sensors: the joint encoders q and qdot (here the next sample of samples.h,
 *      recorded from a host simulation at 1 kHz),
 *   2. estimate the state from them and the previous estimate: HAND_estimate, dt = 1 ms,
 *   3. compute the torques from the estimate: HAND_control,
 *   4. command them: write them to the motor driver (rg_motor_torque, a volatile array standing
 *      in for its registers; zero torques when a status is nonzero).
 * The main thread initialises the estimate, starts the timer and sleeps (WFI) until every
 * sample has been used; the timer is then stopped and the main thread reports what each
 * iteration commanded through ARM semihosting, as main.c does ("sNN" and the torques as
 * IEEE-754 bits; then "ticks N overruns M"), and exits with the number of failed iterations.
 * Nothing is printed from the interrupt: each iteration logs its torques in RAM.
 *
 * Build with -DHAND=<name>, the generated <name>.h/.c and samples.h (RG_LOOP: consecutive
 * samples, RG_DT apart; rg_prev[0], the state 1 ms before the first, initialises the estimate).
 */
#include <stdint.h>

#include "semihost.h"
#include "samples.h"

#ifndef RG_LOOP
#error "loop_main.c needs a samples.h of consecutive samples (rollgen firmware SPEC --measure interrupt)"
#endif

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define CONTROL CAT(HAND, _control)
#define ESTIMATE CAT(HAND, _estimate)

/* SysTick's clock source with CLKSOURCE = 1: the processor clock, 25 MHz on mps2-an386 in QEMU
 * (CLKSOURCE = 0 selects its 1 MHz external reference). Set your part's core clock here. */
#define CORE_CLOCK_HZ 25000000u
#define LOOP_HZ 1000u

/* SysTick and the System Control Block (ARMv7-M Architecture Reference Manual, B3.3 and B3.2) */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u) /* control and status */
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u) /* reload value */
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u) /* current value */
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_TICKINT (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2)
#define SCB_ICSR (*(volatile uint32_t *)0xE000ED04u) /* interrupt control and state */
#define ICSR_PENDSTSET (1u << 26)
#define ICSR_PENDSTCLR (1u << 25)

/* the motor driver's torque registers (a stand-in) */
volatile rg_real rg_motor_torque[RG_NQ];

static rg_real estimate[RG_NSTATE];           /* the loop's state, kept from one iteration to the next */
static rg_real log_tau[RG_NSAMPLES][RG_NQ];   /* what each iteration commanded, */
static int log_status[RG_NSAMPLES];           /* and its status (estimate's, else control's) */
static volatile uint32_t rg_ticks, rg_overruns;

void SysTick_Handler(void);

void SysTick_Handler(void)
{
    const uint32_t k = rg_ticks;
    const rg_real *encoders;
    rg_real next[RG_NSTATE], tau[RG_NQ];
    int status, i;
    if (k >= RG_NSAMPLES) return; /* a tick after the last sample (only if the last one overran) */
    encoders = rg_states[k]; /* the sensors: q and qdot of sample k */
    status = ESTIMATE(encoders + RG_Q_OFFSET, encoders + RG_QDOT_OFFSET, 0, estimate, RG_DT, rg_params, next);
    if (status == 0) {
        for (i = 0; i < RG_NSTATE; ++i) estimate[i] = next[i];
        status = CONTROL(estimate, rg_refs[k], rg_params, tau);
    }
    if (status != 0) {
        for (i = 0; i < RG_NQ; ++i) tau[i] = 0; /* hold safe torques: zero here */
    }
    for (i = 0; i < RG_NQ; ++i) rg_motor_torque[i] = tau[i]; /* the torque command */
    for (i = 0; i < RG_NQ; ++i) log_tau[k][i] = tau[i];
    log_status[k] = status;
    rg_ticks = k + 1;
    if (SCB_ICSR & ICSR_PENDSTSET) rg_overruns = rg_overruns + 1; /* the next tick came during this one */
    if (k + 1 == RG_NSAMPLES) {
        SYST_CSR = 0;                /* the last sample: stop the timer */
        SCB_ICSR = ICSR_PENDSTCLR;
    }
}

/* Sleep until SysTick's interrupt. Interrupts are masked (cpsid i) while the main thread looks at
 * rg_ticks, so that no tick falls between its check and the WFI; WFI wakes when the interrupt is
 * pending, even masked, "cpsie i" lets it be taken right there, and the handler returns to
 * rg_woken (where the instruction-counting plugin stops counting), which masks them again. */
__attribute__((noinline, noclone)) static void wait_for_tick(void)
{
    __asm__ volatile("wfi\n\tcpsie i\n\t.global rg_woken\nrg_woken:\n\tcpsid i" ::: "memory");
}

static int put_dec(uint32_t v, char *out)
{
    char tmp[10];
    int n = 0, m = 0;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) out[m++] = tmp[--n];
    return m;
}

int main(void)
{
    int k, i, failures = 0;
    char line[4 + 9 * RG_NQ + 32]; /* "sNN", " xxxxxxxx" per torque, newline, NUL; or the tick line */
    int n;
    /* start-up: the estimate from a known pose (the recorded state 1 ms before the first sample) */
    for (i = 0; i < RG_NSTATE; ++i) estimate[i] = rg_prev[0][i];
    __asm__ volatile("cpsid i" ::: "memory");
    SYST_RVR = CORE_CLOCK_HZ / LOOP_HZ - 1u; /* 1 kHz */
    SYST_CVR = 0;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
    while (rg_ticks < RG_NSAMPLES) wait_for_tick();
    __asm__ volatile("cpsie i" ::: "memory");

    for (k = 0; k < RG_NSAMPLES; ++k) {
        int status = log_status[k];
        n = 0;
        if (status != 0) ++failures;
        line[n++] = 's';
        if (status < 0 || status > 99) status = 99;
        if (status >= 10) line[n++] = (char)('0' + status / 10);
        line[n++] = (char)('0' + status % 10);
        for (i = 0; i < RG_NQ; ++i) {
            union { float f; uint32_t u; } bits;
            bits.f = (float)log_tau[k][i];
            line[n++] = ' ';
            semihost_hex(bits.u, line + n);
            n += 8;
        }
        line[n++] = '\n';
        line[n] = 0;
        semihost_write(line);
    }
    n = 0;
    for (i = 0; "ticks "[i]; ++i) line[n++] = "ticks "[i];
    n += put_dec(rg_ticks, line + n);
    for (i = 0; " overruns "[i]; ++i) line[n++] = " overruns "[i];
    n += put_dec(rg_overruns, line + n);
    line[n++] = '\n';
    line[n] = 0;
    semihost_write(line);
    return failures;
}
