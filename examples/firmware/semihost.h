/* ARM semihosting: text to the host's console and the program's exit status (bkpt 0xAB). */
#ifndef SEMIHOST_H
#define SEMIHOST_H

void semihost_write(const char *text);
void semihost_exit(int status) __attribute__((noreturn));

#endif
