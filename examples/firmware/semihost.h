/* ARM semihosting: text to the host's console and the program's exit status (bkpt 0xAB). */
#ifndef SEMIHOST_H
#define SEMIHOST_H

#include <stdint.h>

void semihost_write(const char *text);
/* v as 8 lowercase hexadecimal digits at out[0..7] (no terminator): exact IEEE-754 bits, no printf. */
void semihost_hex(uint32_t v, char *out);
void semihost_exit(int status) __attribute__((noreturn));

#endif
