/**
 * @file tsg_pil_host.c
 * @brief Host side of the processor-in-the-loop run (see tsg_pil_host.h); host/test code.
 */
#include "tsg_pil_host.h"

#include <string.h>

#ifndef TSG_USE_FLOAT
#error "tsg_pil_host.c is built with -DTSG_USE_FLOAT: the emulated target runs the float core"
#endif

/** Bytes of the mailbox inputs y, r, v (tsg_target_pil_t at offset 0). */
#define TSG_PIL_IN_BYTES 40u
/** Offset and bytes of the mailbox outputs u, xhat, lhat, status. */
#define TSG_PIL_OUT_OFFSET 40u
#define TSG_PIL_OUT_BYTES 44u

/** @brief Records the first failure of a run and stops the emulation.
 *  @param[in,out] c    run state
 *  @param[in]     kind TSG_PIL_FAIL_* */
static void pil_fail(tsg_pil_ctx_t *c, int kind)
{
    if (c->fail == TSG_PIL_FAIL_NONE) {
        c->fail = kind;
        c->fail_step = c->k;
    }
    (void)c->api.emu_stop(c->uc);
}

/** @brief Index of the block (start, size), charged through the miss callback when new.
 *  @param[in,out] c     run state
 *  @param[in]     start block address
 *  @param[in]     size  block size in bytes
 *  @return the block's index, or -1 (table full or the callback failed) */
static int32_t pil_block(tsg_pil_ctx_t *c, uint32_t start, uint32_t size)
{
    const uint64_t key = ((uint64_t)start << 32) | (uint64_t)size;
    const uint32_t mask = c->table_size - 1u;
    uint32_t i = ((start >> 1) ^ (size * 2654435761u)) & mask;
    int32_t id;
    while (c->keys[i] != 0u) {
        if (c->keys[i] == key) {
            return c->slot_id[i];
        }
        i = (i + 1u) & mask;
    }
    if (c->n_blocks >= c->max_blocks || 2u * (c->n_blocks + 1u) > c->table_size || c->miss == NULL) {
        return -1;
    }
    id = c->miss(c->miss_user, start, size);
    if (id < 0 || (uint32_t)id != c->n_blocks) {
        return -1;
    }
    c->keys[i] = key;
    c->slot_id[i] = id;
    c->n_blocks += 1u;
    return id;
}

/** @brief Adds a block to the current step.
 *  @param[in,out] c      run state
 *  @param[in]     id     block index
 *  @param[in]     cycles its base cycles here (after the pipelining rule) */
static void pil_charge(tsg_pil_ctx_t *c, int32_t id, uint64_t cycles)
{
    c->n += c->blk_n[id];
    c->base += cycles;
    c->prev_ls = c->blk_last_ls[id];
    c->blk_runs[id] += 1u;
}

void tsg_pil_block_hook(void *uc, uint64_t address, uint32_t size, void *user_data)
{
    tsg_pil_ctx_t *c = (tsg_pil_ctx_t *)user_data;
    const uint32_t start = (uint32_t)address;
    int32_t id;
    (void)uc;
    if (c->fail != TSG_PIL_FAIL_NONE) {
        return;
    }
    c->blocks += 1u;
    if (c->blocks > c->block_cap) {
        pil_fail(c, TSG_PIL_FAIL_BLOCKS);
        return;
    }
    if (c->in_step != 0u) {
        if (start != c->prev_end) {
            c->n_taken += 1u;
        }
        if (start == c->ret) {
            c->in_step = 0u;
            if (c->base + (uint64_t)c->refill * c->n_taken > c->cycle_cap) {
                pil_fail(c, TSG_PIL_FAIL_CYCLES);
                return;
            }
            if (c->k - c->k0 >= c->capacity) {
                pil_fail(c, TSG_PIL_FAIL_CAPACITY);
                return;
            }
            c->instructions[c->k - c->k0] = (uint32_t)c->n;
            c->base_cycles[c->k - c->k0] = (uint32_t)c->base;
            c->taken[c->k - c->k0] = (uint32_t)c->n_taken;
            c->step_done = 1u;
        } else {
            id = pil_block(c, start, size);
            if (id < 0) {
                pil_fail(c, TSG_PIL_FAIL_MISS);
                return;
            }
            /* a block entered by fall-through may pipeline its first load/store with the last one */
            pil_charge(c, id, (uint64_t)c->blk_base[id] -
                                  (uint64_t)(start == c->prev_end && c->prev_ls != 0u && c->blk_first_ls[id] != 0u));
            if (c->base + (uint64_t)c->refill * c->n_taken > c->cycle_cap) {
                pil_fail(c, TSG_PIL_FAIL_CYCLES);
                return;
            }
        }
    } else if (start == c->step_addr) {
        uint32_t lr = 0u;
        uint32_t sp = 0u;
        id = pil_block(c, start, size);
        if (id < 0) {
            pil_fail(c, TSG_PIL_FAIL_MISS);
            return;
        }
        (void)c->api.reg_read(c->uc, c->api.reg_lr, &lr);
        (void)c->api.reg_read(c->uc, c->api.reg_sp, &sp);
        c->in_step = 1u;
        c->ret = lr & ~1u;
        if (sp < c->min_sp) {
            c->min_sp = sp;
        }
        c->n = 0u;
        c->base = 0u;
        c->n_taken = 0u;
        pil_charge(c, id, c->blk_base[id]);
    } else {
        /* the harness around tsg_step: not counted */
    }
    c->prev_end = start + size;
}

uint32_t tsg_pil_step(void *ctx, tsg_instance_t *inst, const tsg_real_t y[2], const tsg_real_t r[4],
                      const tsg_real_t v[4], tsg_real_t u[4])
{
    tsg_pil_ctx_t *c = (tsg_pil_ctx_t *)ctx;
    unsigned char in[TSG_PIL_IN_BYTES];
    unsigned char out[TSG_PIL_OUT_BYTES];
    uint32_t reg;
    uint32_t pc = 0u;
    uint32_t status;
    int err;
    int j;
    if (u != NULL) {
        for (j = 0; j < 4; ++j) {
            u[j] = 0.0f;
        }
    }
    if (c == NULL || inst == NULL || y == NULL || r == NULL || v == NULL || u == NULL ||
        c->fail != TSG_PIL_FAIL_NONE) {
        return TSG_STATUS_ERR_ARG;
    }
    if (c->k - c->k0 >= c->capacity) {
        c->fail = TSG_PIL_FAIL_CAPACITY;
        c->fail_step = c->k;
        return TSG_STATUS_ERR_ARG;
    }
    memcpy(&in[0], y, 2u * sizeof(float));
    memcpy(&in[8], r, 4u * sizeof(float));
    memcpy(&in[24], v, 4u * sizeof(float));
    err = c->api.mem_write(c->uc, c->mailbox, in, TSG_PIL_IN_BYTES);
    reg = c->stack_top;
    err |= c->api.reg_write(c->uc, c->api.reg_sp, &reg);
    reg = c->return_addr | 1u;
    err |= c->api.reg_write(c->uc, c->api.reg_lr, &reg);
    reg = c->mailbox;
    err |= c->api.reg_write(c->uc, c->api.reg_r0, &reg);
    if (err != 0) {
        c->fail = TSG_PIL_FAIL_FAULT;
        c->fail_step = c->k;
        c->fail_err = err;
        return TSG_STATUS_ERR_ARG;
    }
    c->step_done = 0u;
    c->blocks = 0u;
    c->in_step = 0u;
    c->prev_end = 0xFFFFFFFFu;
    c->prev_ls = 0u;
    err = c->api.emu_start(c->uc, (uint64_t)(c->entry | 1u), (uint64_t)c->return_addr, 0u, 0u);
    (void)c->api.reg_read(c->uc, c->api.reg_pc, &pc);
    if (err != 0 && c->fail == TSG_PIL_FAIL_NONE) {
        c->fail = TSG_PIL_FAIL_FAULT;
        c->fail_step = c->k;
        c->fail_err = err;
    } else if (c->fail == TSG_PIL_FAIL_NONE && pc != c->return_addr) {
        c->fail = TSG_PIL_FAIL_RETURN;
        c->fail_step = c->k;
    } else if (c->fail == TSG_PIL_FAIL_NONE && c->step_done == 0u) {
        c->fail = TSG_PIL_FAIL_NO_STEP;
        c->fail_step = c->k;
    } else {
        /* returned after one complete step, or failed in the block hook */
    }
    if (c->fail != TSG_PIL_FAIL_NONE) {
        c->fail_pc = pc;
        return TSG_STATUS_ERR_ARG;
    }
    if (c->api.mem_read(c->uc, (uint64_t)c->mailbox + TSG_PIL_OUT_OFFSET, out, TSG_PIL_OUT_BYTES) != 0) {
        c->fail = TSG_PIL_FAIL_FAULT;
        c->fail_step = c->k;
        c->fail_pc = pc;
        return TSG_STATUS_ERR_ARG;
    }
    memcpy(u, &out[0], 4u * sizeof(float));
    memcpy(inst->xhat, &out[16], 4u * sizeof(float));
    memcpy(inst->lhat, &out[32], 2u * sizeof(float));
    memcpy(&status, &out[40], sizeof status);
    c->k += 1u;
    return status;
}
