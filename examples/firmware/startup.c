/* Vector table and reset handler for a bare-metal Cortex-M4F (QEMU mps2-an386).
 * The reset handler copies .data, zeroes .bss, enables the FPU, runs main and reports its
 * status to the host through semihosting. SysTick_Handler (the system timer's interrupt) is
 * default_handler unless the program defines it (loop_main.c does: the 1 kHz control loop). */
#include <stdint.h>

#include "semihost.h"

extern uint32_t _data_load, _data_start, _data_end, _bss_start, _bss_end, _stack_top;
extern int main(void);

void reset_handler(void);
void default_handler(void);
void SysTick_Handler(void) __attribute__((weak, alias("default_handler")));

void reset_handler(void)
{
    uint32_t *src = &_data_load, *dst = &_data_start;
    while (dst < &_data_end) *dst++ = *src++;
    for (dst = &_bss_start; dst < &_bss_end;) *dst++ = 0;
    /* CPACR: full access to the coprocessors CP10 and CP11 (the single-precision FPU) */
    *(volatile uint32_t *)0xE000ED88 |= (0xFu << 20);
    __asm__ volatile("dsb\n\tisb");
    semihost_exit(main());
}

void default_handler(void)
{
    semihost_write("fault\n");
    semihost_exit(99);
}

/* Initial stack pointer, then the exceptions 1-15: reset, NMI, hard fault, memory management,
 * bus and usage fault, 4 reserved, SVCall, debug monitor, reserved, PendSV, SysTick. */
typedef void (*handler_t)(void);
__attribute__((section(".vectors"), used)) static const handler_t vectors[16] = {
    (handler_t)(uintptr_t)&_stack_top, reset_handler, default_handler, default_handler, default_handler,
    default_handler, default_handler, 0, 0, 0, 0, default_handler, default_handler, 0, default_handler,
    SysTick_Handler,
};
