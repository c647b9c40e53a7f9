/*
 * QEMU TCG plugin (host-built) that counts the guest instructions executed between two marker
 * functions: counting starts when the instruction at `begin=ADDR` executes and stops at
 * `end=ADDR`; neither marker instruction is counted, unless `count_begin=1` (begin is then the
 * first instruction of what is measured, e.g. an interrupt handler's entry, and is counted).
 * Writes "regions instructions instructions-of-the-last-region most-in-one-region" to `out=FILE` when
 * QEMU exits. Used by
 * `rollgen firmware` to count the instructions of each NAME_control call, or of each SysTick
 * interrupt of the control loop, exactly (QEMU models no cycles). Debian's QEMU supports plugins but ships no header, so the few API entry points used
 * are declared here (QEMU plugin API version 1, QEMU 7.x).
 */
#include <inttypes.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef uint64_t qemu_plugin_id_t;
typedef struct {
    const char *target_name;
    struct { int min, cur; } version;
    bool system_emulation;
    union { struct { int smp_vcpus, max_vcpus; } system; };
} qemu_info_t;
struct qemu_plugin_tb;
struct qemu_plugin_insn;
enum qemu_plugin_cb_flags { QEMU_PLUGIN_CB_NO_REGS, QEMU_PLUGIN_CB_R_REGS, QEMU_PLUGIN_CB_RW_REGS };
typedef void (*qemu_plugin_vcpu_udata_cb_t)(unsigned int vcpu_index, void *userdata);
typedef void (*qemu_plugin_udata_cb_t)(qemu_plugin_id_t id, void *userdata);
typedef void (*qemu_plugin_vcpu_tb_trans_cb_t)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb);
void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, qemu_plugin_vcpu_tb_trans_cb_t cb);
void qemu_plugin_register_vcpu_insn_exec_cb(struct qemu_plugin_insn *insn, qemu_plugin_vcpu_udata_cb_t cb,
                                            enum qemu_plugin_cb_flags flags, void *userdata);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, qemu_plugin_udata_cb_t cb, void *userdata);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
struct qemu_plugin_insn *qemu_plugin_tb_get_insn(const struct qemu_plugin_tb *tb, size_t idx);
uint64_t qemu_plugin_insn_vaddr(const struct qemu_plugin_insn *insn);

__attribute__((visibility("default"))) int qemu_plugin_version = 1;

static uint64_t begin_addr, end_addr, count, regions, region_start, last_region, max_region;
static int counting, count_begin;
static const char *out_path = "count.txt";

static void on_begin(unsigned int vcpu, void *u) { (void)vcpu; (void)u; counting = 1; ++regions; region_start = count; }
static void on_end(unsigned int vcpu, void *u)
{
    (void)vcpu;
    (void)u;
    counting = 0;
    last_region = count - region_start;
    if (last_region > max_region) max_region = last_region;
}
static void on_insn(unsigned int vcpu, void *u) { (void)vcpu; (void)u; count += (uint64_t)counting; }

static void on_translate(qemu_plugin_id_t id, struct qemu_plugin_tb *tb)
{
    size_t i, n = qemu_plugin_tb_n_insns(tb);
    (void)id;
    for (i = 0; i < n; ++i) {
        struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
        uint64_t a = qemu_plugin_insn_vaddr(insn);
        if (a == begin_addr) qemu_plugin_register_vcpu_insn_exec_cb(insn, on_begin, QEMU_PLUGIN_CB_NO_REGS, NULL);
        else if (a == end_addr) qemu_plugin_register_vcpu_insn_exec_cb(insn, on_end, QEMU_PLUGIN_CB_NO_REGS, NULL);
        /* the marker instructions themselves are not counted (begin is, with count_begin=1: its
         * callback runs after on_begin's, in the order they were registered) */
        if ((a != begin_addr || count_begin) && a != end_addr)
            qemu_plugin_register_vcpu_insn_exec_cb(insn, on_insn, QEMU_PLUGIN_CB_NO_REGS, NULL);
    }
}

static void on_qemu_exit(qemu_plugin_id_t id, void *u)
{
    FILE *f = fopen(out_path, "w");
    (void)id;
    (void)u;
    if (f) {
        fprintf(f, "%" PRIu64 " %" PRIu64 " %" PRIu64 " %" PRIu64 "\n", regions, count, last_region, max_region);
        fclose(f);
    }
}

__attribute__((visibility("default"))) int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info,
                                                               int argc, char **argv)
{
    int i;
    (void)info;
    for (i = 0; i < argc; ++i) {
        if (strncmp(argv[i], "begin=", 6) == 0) begin_addr = strtoull(argv[i] + 6, NULL, 0);
        else if (strncmp(argv[i], "end=", 4) == 0) end_addr = strtoull(argv[i] + 4, NULL, 0);
        else if (strncmp(argv[i], "out=", 4) == 0) out_path = argv[i] + 4;
        else if (strncmp(argv[i], "count_begin=", 12) == 0) count_begin = atoi(argv[i] + 12);
    }
    if (!begin_addr || !end_addr) return -1;
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_translate);
    qemu_plugin_register_atexit_cb(id, on_qemu_exit, NULL);
    return 0;
}
