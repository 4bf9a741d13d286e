/**
 * @file tsg_pil_host.h
 * @brief Host side of the processor-in-the-loop run: the SIL loop's controller hook that
 *        executes each period on the emulated Cortex-M4F, and a native block hook that
 *        counts instructions and cycles of every tsg_step call.
 *
 * Host/test code, not firmware. Compiled with -DTSG_USE_FLOAT (the instance layout of the
 * float SIL module) into a cffi module by python/tsgyro_rt/pil.py. It calls unicorn through
 * the function pointers of tsg_pil_uc_api_t (taken from the library the unicorn package
 * loaded), so it neither includes nor links unicorn.
 *
 * The block hook is the C form of target._StepCounter.on_block: the same charge of each
 * translated block (its base cycles, first/last single load/store, instruction count, all
 * computed once per block by the Python cycle model through the miss callback), the same
 * pipelining across a fall-through, the same taken-branch count, hence the same figures.
 *
 * C99, no dynamic memory (the caller provides every table), no global state, no stdio.
 */
#ifndef TSG_PIL_HOST_H
#define TSG_PIL_HOST_H

#include <stddef.h>
#include <stdint.h>

#include "../tsg_ctrl.h"

#ifdef __cplusplus
extern "C" {
#endif

/** unicorn's uc_emu_start. */
typedef int (*tsg_uc_emu_start_fn)(void *uc, uint64_t begin, uint64_t until, uint64_t timeout, size_t count);
/** unicorn's uc_emu_stop. */
typedef int (*tsg_uc_emu_stop_fn)(void *uc);
/** unicorn's uc_mem_write. */
typedef int (*tsg_uc_mem_write_fn)(void *uc, uint64_t address, const void *bytes, uint64_t size);
/** unicorn's uc_mem_read. */
typedef int (*tsg_uc_mem_read_fn)(void *uc, uint64_t address, void *bytes, uint64_t size);
/** unicorn's uc_reg_write. */
typedef int (*tsg_uc_reg_write_fn)(void *uc, int regid, const void *value);
/** unicorn's uc_reg_read. */
typedef int (*tsg_uc_reg_read_fn)(void *uc, int regid, void *value);

/** The unicorn functions and register ids the hooks use. */
typedef struct {
    tsg_uc_emu_start_fn emu_start; /**< uc_emu_start */
    tsg_uc_emu_stop_fn emu_stop;   /**< uc_emu_stop */
    tsg_uc_mem_write_fn mem_write; /**< uc_mem_write */
    tsg_uc_mem_read_fn mem_read;   /**< uc_mem_read */
    tsg_uc_reg_write_fn reg_write; /**< uc_reg_write */
    tsg_uc_reg_read_fn reg_read;   /**< uc_reg_read */
    int reg_r0;                    /**< UC_ARM_REG_R0 */
    int reg_sp;                    /**< UC_ARM_REG_SP */
    int reg_lr;                    /**< UC_ARM_REG_LR */
    int reg_pc;                    /**< UC_ARM_REG_PC */
} tsg_pil_uc_api_t;

/**
 * Called by the block hook for a translated block it has not seen: fills the block's
 * charge at index id of the tables and returns id (the next free index), or -1 on
 * error (the run then fails with TSG_PIL_FAIL_MISS).
 */
typedef int32_t (*tsg_pil_miss_fn)(void *user, uint32_t start, uint32_t size);

#define TSG_PIL_FAIL_NONE 0      /**< no failure */
#define TSG_PIL_FAIL_FAULT 1     /**< uc_emu_start returned an error (fail_err, fail_pc) */
#define TSG_PIL_FAIL_CYCLES 2    /**< the step ran past cycle_cap cycles */
#define TSG_PIL_FAIL_BLOCKS 3    /**< the call ran past block_cap translated blocks */
#define TSG_PIL_FAIL_RETURN 4    /**< the call stopped elsewhere than at the return address */
#define TSG_PIL_FAIL_NO_STEP 5   /**< the call returned without a complete tsg_step call */
#define TSG_PIL_FAIL_MISS 6      /**< the miss callback failed or the block table is full */
#define TSG_PIL_FAIL_CAPACITY 7  /**< more steps since k0 than the per-step arrays hold */

/** State of a PIL run (one per run; every table is the caller's memory). */
typedef struct {
    /* configuration */
    void *uc;                  /**< the uc_engine */
    tsg_pil_uc_api_t api;      /**< unicorn functions */
    uint32_t entry;            /**< address of tsg_target_pil_step (Thumb bit clear) */
    uint32_t step_addr;        /**< address of tsg_step (Thumb bit clear) */
    uint32_t return_addr;      /**< where the call returns to (emulation stops there) */
    uint32_t stack_top;        /**< SP at the call */
    uint32_t mailbox;          /**< address of the tsg_target_pil_t in the emulated memory */
    uint32_t refill;           /**< pipeline refill P of a taken branch */
    uint64_t cycle_cap;        /**< a step past this many cycles fails the run */
    uint64_t block_cap;        /**< a call past this many translated blocks fails the run */
    tsg_pil_miss_fn miss;      /**< charge of a new block */
    void *miss_user;           /**< passed to miss */
    /* block table: open addressing over (start, size), table_size a power of two */
    uint64_t *keys;            /**< table_size slots, 0 = empty, else (start << 32 | size) */
    int32_t *slot_id;          /**< block index of each slot */
    uint32_t table_size;       /**< slots of keys and slot_id */
    uint32_t max_blocks;       /**< capacity of the per-block arrays */
    uint32_t n_blocks;         /**< blocks charged so far */
    uint32_t *blk_n;           /**< instructions of each block */
    uint32_t *blk_base;        /**< base cycles of each block */
    uint8_t *blk_first_ls;     /**< its first instruction is a single load/store */
    uint8_t *blk_last_ls;      /**< its last instruction is a single load/store */
    uint64_t *blk_runs;        /**< executions of each block inside tsg_step */
    /* per-step results of the steps k0 .. k0 + capacity - 1 */
    uint32_t *instructions;    /**< instructions of step k */
    uint32_t *base_cycles;     /**< cycles without refills of step k */
    uint32_t *taken;           /**< taken branches of step k */
    uint64_t capacity;         /**< entries of the per-step arrays */
    uint64_t k;                /**< steps done */
    uint64_t k0;               /**< the step in entry 0 of the per-step arrays (the host reads them and
                                    moves k0 to k after each chunk: the arrays hold a chunk, not a run) */
    uint32_t min_sp;           /**< lowest SP at the entry of tsg_step */
    /* state of the block hook */
    uint32_t in_step;          /**< inside tsg_step */
    uint32_t ret;              /**< return address of the current tsg_step call */
    uint32_t prev_end;         /**< end of the previous block */
    uint32_t prev_ls;          /**< the previous block ended with a single load/store */
    uint32_t step_done;        /**< a tsg_step call completed in this call */
    uint64_t n;                /**< instructions of the current step */
    uint64_t base;             /**< base cycles of the current step */
    uint64_t n_taken;          /**< taken branches of the current step */
    uint64_t blocks;           /**< blocks of the current call */
    /* failure */
    int fail;                  /**< TSG_PIL_FAIL_* of the first failure */
    uint64_t fail_step;        /**< step of the failure */
    int fail_err;              /**< uc_err of a fault */
    uint32_t fail_pc;          /**< PC when the failing call stopped */
} tsg_pil_ctx_t;

/**
 * @brief unicorn block hook (uc_cb_hookcode_t; user_data = the tsg_pil_ctx_t): charges
 *        the blocks of every tsg_step call, records each call's counts, enforces the caps.
 * @param[in] uc      the uc_engine
 * @param[in] address start of the translated block
 * @param[in] size    its size in bytes
 * @param[in,out] user_data the run's tsg_pil_ctx_t
 */
void tsg_pil_block_hook(void *uc, uint64_t address, uint32_t size, void *user_data);

/**
 * @brief The SIL loop's controller hook (tsg_sil_step_fn): one period on the emulated target.
 *
 * Writes y, r and v into the mailbox, calls tsg_target_pil_step() in the emulator and
 * reads back u, the state after the step (copied into inst->xhat and inst->lhat) and
 * the status. After a failure (ctx->fail) it does not emulate any more: it writes u = 0
 * and returns TSG_STATUS_ERR_ARG until the caller stops the run.
 * @param[in,out] ctx  the run's tsg_pil_ctx_t
 * @param[in,out] inst the host instance (receives the target's xhat and lhat)
 * @param[in]     y    measurement
 * @param[in]     r    reference
 * @param[in]     v    reference rate
 * @param[out]    u    command (4 entries)
 * @return the target's step status, or TSG_STATUS_ERR_ARG after a failure
 */
uint32_t tsg_pil_step(void *ctx, tsg_instance_t *inst, const tsg_real_t y[2], const tsg_real_t r[4],
                      const tsg_real_t v[4], tsg_real_t u[4]);

#ifdef __cplusplus
}
#endif

#endif /* TSG_PIL_HOST_H */
