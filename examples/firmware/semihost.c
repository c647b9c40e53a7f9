#include "semihost.h"

#include <stdint.h>

static uint32_t semihost_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void semihost_write(const char *text)
{
    semihost_call(0x04, text); /* SYS_WRITE0 */
}

void semihost_exit(int status)
{
    /* SYS_EXIT_EXTENDED: ADP_Stopped_ApplicationExit with the status as the exit code */
    const uint32_t block[2] = {0x20026u, (uint32_t)status};
    for (;;) semihost_call(0x20, block);
}

void semihost_hex(uint32_t v, char *out)
{
    static const char digits[] = "0123456789abcdef";
    int i;
    for (i = 7; i >= 0; --i) {
        out[i] = digits[v & 0xFu];
        v >>= 4;
    }
}
