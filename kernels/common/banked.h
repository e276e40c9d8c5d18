/* kernels/common/banked.h -- the banked accumulator that ends every reduction pipeline (the
 * tracking core, kernels/tracking/, and the Sim(3) alignment core, kernels/sim3/).
 *
 * Every sum is spread over lane-bank sets to hide the adder latency: lane l of block i adds into
 * bank (i mod LSD_BANKED_LANE_BANKS) * LSD_VEC + l, through the pipeline's own NAME_acc_add (its
 * Jacobians and sums). At the end the banks are combined once, in a fixed order (the lane-bank
 * sets in order, then the lanes in order), so the result never depends on timing and the NumPy
 * references reproduce it bit for bit. The stage is a pipeline's sink: it writes the compute
 * unit's LSD_BANKED_NSUM raw sums and one flag byte per keypoint.
 *
 * The includer (the pipeline's accumulate.cl) defines, before it includes this header:
 *   LSD_BANKED_NSUM        the sums per bank (TRACK_NSUM, SIM3_NSUM)
 *   LSD_BANKED_LANE_BANKS  the lane-bank sets, BANKS / UNROLL (TRACK_LANE_BANKS, ...)
 * LSD_VEC, the lanes per block, comes from the pipeline's params header.
 *
 * Memory out: result[cu * LSD_BANKED_NSUM + k], the raw sums of compute unit cu
 *             flags[(cu * n_blk + i) * LSD_VEC + lane] = term.flags of that keypoint
 *
 * LSD_BANKED_REDUCE(TERM, PRODUCE, ADD) is the whole loop of a kernel that reduces n_blk blocks
 * per compute unit: for block i it runs PRODUCE, a statement that sets `TERM t` (from a channel
 * in the accumulate stage, from the stage functions in the fused kernel; `base + i` is the block's
 * index in the keypoint buffers), adds t with ADD(bank, t), stores the flags, and finally writes
 * the sums. It uses the kernel's arguments n_blk, result and flags by name.
 */
#ifndef LSD_COMMON_BANKED_H
#define LSD_COMMON_BANKED_H

#include "common/channels.h"

#if !defined(LSD_BANKED_NSUM) || !defined(LSD_BANKED_LANE_BANKS)
#error "define LSD_BANKED_NSUM and LSD_BANKED_LANE_BANKS before including common/banked.h"
#endif

static inline void lsd_banked_clear(vfloat acc[LSD_BANKED_LANE_BANKS][LSD_BANKED_NSUM])
{
    for (int b = 0; b < LSD_BANKED_LANE_BANKS; ++b) {
        UNROLL_LOOP(LSD_BANKED_NSUM)
        for (int k = 0; k < LSD_BANKED_NSUM; ++k) acc[b][k] = (vfloat)0.0f;
    }
}

/* Combine the banks in a fixed order and write this compute unit's sums. */
static inline void lsd_banked_finish(vfloat acc[LSD_BANKED_LANE_BANKS][LSD_BANKED_NSUM],
                                     __global float *restrict result)
{
    for (int k = 0; k < LSD_BANKED_NSUM; ++k) {
        vfloat s = acc[0][k];
        for (int b = 1; b < LSD_BANKED_LANE_BANKS; ++b) s += acc[b][k];
        float lanes[LSD_VEC];
        VSTORE(s, lanes);
        float total = lanes[0];
        for (int l = 1; l < LSD_VEC; ++l) total += lanes[l];
        result[(size_t)LSD_CU_ID * LSD_BANKED_NSUM + k] = total;
    }
}

#define LSD_BANKED_REDUCE(TERM, PRODUCE, ADD)                                                      \
    vfloat acc[LSD_BANKED_LANE_BANKS][LSD_BANKED_NSUM] REGISTER_ARRAY;                             \
    lsd_banked_clear(acc);                                                                         \
    const size_t base = (size_t)LSD_CU_ID * n_blk;                                                 \
    PIPELINE_LOOP                                                                                  \
    for (uint i = 0; i < n_blk; ++i) {                                                             \
        TERM t;                                                                                    \
        PRODUCE;                                                                                   \
        ADD(acc[i % LSD_BANKED_LANE_BANKS], t);                                                    \
        VSTORE(VCONVERT(uchar, t.flags), flags + (base + i) * LSD_VEC);                            \
    }                                                                                              \
    lsd_banked_finish(acc, result)

#endif /* LSD_COMMON_BANKED_H */
