/* kernels/tracking/accumulate.cl -- tracking stage 5: linear-system accumulation (and output).
 *
 * For every in-bounds point, the Jacobian row of the warped intensity w.r.t. a left increment
 * xi = (v, w) at p' = (x, y, z) (facts 4.5), with focal-scaled gradients Gx, Gy:
 *   J = [ Gx/z, Gy/z, -(x Gx + y Gy)/z^2, -(x y/z^2) Gx - (1 + y^2/z^2) Gy,
 *         (1 + x^2/z^2) Gx + (x y/z^2) Gy, (-y Gx + x Gy)/z ]
 * and the sums A += w J J^T (21 unique entries), g += w r J, err += w r^2, usage, in-bounds,
 * good and bad counts; then the five weighted sums of the affine brightness fit (host/tracker.py
 * fits I_frame ~ a I_keyframe + b in closed form between LM iterations, docs/photometric.md):
 * sum w, sum w K, sum w K^2, sum w F, sum w K F with K = iref, F = inew of the term.
 *
 * Banks: every sum is spread over TRACK_BANKS partial sums to hide the adder latency, combined
 * once at the end in a fixed order (the banked accumulator of kernels/common/banked.h, with
 * TRACK_NSUM sums and TRACK_LANE_BANKS lane-bank sets). This stage is the pipeline's sink: it
 * writes the per-compute-unit sums and the per-keypoint flags to memory.
 *
 * Channels  : ch_residual_to_accumulate (track_term) in, n_blk blocks per compute unit
 * Memory out: result[cu * TRACK_NSUM + k], k = 0..20 A (row-major upper triangle), 21..26 g,
 *             27 err, 28 usage, 29 in-bounds count, 30 good count, 31 bad count, 32 sum w,
 *             33 sum w K, 34 sum w K^2, 35 sum w F, 36 sum w K F (raw sums; the host divides
 *             by the in-bounds count and sets b = -g / N)
 *             flags[(cu * n_blk + i) * TRACK_UNROLL + lane] = flags of that keypoint
 * Arguments : n_blk, result, flags
 * Parameters: TRACK_BANKS, TRACK_UNROLL, TRACK_CU
 */
#include "tracking/channels.h"
#define LSD_BANKED_NSUM TRACK_NSUM
#define LSD_BANKED_LANE_BANKS TRACK_LANE_BANKS
#include "common/banked.h"

static inline void track_jacobian(const track_term t, vfloat J[6])
{
    const vfloat iz = 1.0f / t.z;
    const vfloat nx = t.x * iz;
    const vfloat ny = t.y * iz;
    J[0] = t.gx * iz;
    J[1] = t.gy * iz;
    J[2] = -(nx * t.gx + ny * t.gy) * iz;
    J[3] = -(nx * ny) * t.gx - (1.0f + ny * ny) * t.gy;
    J[4] = (1.0f + nx * nx) * t.gx + (nx * ny) * t.gy;
    J[5] = -ny * t.gx + nx * t.gy;
}

/* Add one block into one lane-bank set. Out-of-bounds lanes add exact zeros. */
static inline void track_acc_add(vfloat bank[TRACK_NSUM], const track_term t)
{
    const vint inb = (t.flags & TRACK_FLAG_IN_BOUNDS) != 0;
    const vint good = (t.flags & TRACK_FLAG_GOOD) != 0;
    vfloat J[6];
    track_jacobian(t, J);
    UNROLL_LOOP(6)
    for (int i = 0; i < 6; ++i) J[i] = VSEL((vfloat)0.0f, J[i], inb);
    int k = 0;
    UNROLL_LOOP(6)
    for (int i = 0; i < 6; ++i) {
        const vfloat wJi = t.w * J[i];
        UNROLL_LOOP(6)
        for (int j = i; j < 6; ++j) bank[k++] += wJi * J[j];
    }
    const vfloat wr = t.w * t.r;
    UNROLL_LOOP(6)
    for (int i = 0; i < 6; ++i) bank[21 + i] += wr * J[i];
    const vfloat one = (vfloat)1.0f;
    const vfloat zero = (vfloat)0.0f;
    bank[27] += wr * t.r;
    bank[28] += t.usage;
    bank[29] += VSEL(zero, one, inb);
    bank[30] += VSEL(zero, one, inb & good);
    bank[31] += VSEL(zero, one, inb & ~good);
    const vfloat wk = t.w * t.iref; /* w, iref, inew are 0 outside the image (residual stage) */
    bank[32] += t.w;
    bank[33] += wk;
    bank[34] += wk * t.iref;
    bank[35] += t.w * t.inew;
    bank[36] += wk * t.inew;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void track_accumulate(const uint n_blk, __global float *restrict result,
                                   __global uchar *restrict flags
                                   CH_IN(ch_residual_to_accumulate, track_term))
{
    CH_OPEN(ch_residual_to_accumulate);
    LSD_BANKED_REDUCE(track_term, CH_READ(ch_residual_to_accumulate, t), track_acc_add);
    CH_CLOSE_READ(ch_residual_to_accumulate);
}
#endif
