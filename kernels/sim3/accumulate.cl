/* kernels/sim3/accumulate.cl -- Sim(3) stage 6: the 7x7 banked linear-system accumulator.
 *
 * Two Jacobian rows per in-bounds point, over the left increment (v, w, sigma) (facts 5), at
 * p' = (x, y, z) with the focal-scaled ESM gradient (Gx, Gy):
 *   photometric Jp = [ Gx/z, Gy/z, -(x Gx + y Gy)/z^2, -(x y/z^2) Gx - (1 + y^2/z^2) Gy,
 *                      (1 + x^2/z^2) Gx + (x y/z^2) Gy, (-y Gx + x Gy)/z, 0 ]
 *                    (the SE3 row of kernels/tracking/accumulate.cl; a scaling about the target
 *                    camera centre does not move the projection)
 *   depth       Jd = [ 0, 0, 1/z^2, y/z^2, -x/z^2, 0, 1/z ]   (only with a depth residual)
 * Both residual derivatives are -(row). Sums, per entry, in this order:
 *   A[i][j] += (wp Jp_i) Jp_j + (wd Jd_i) Jd_j        (28 entries, upper triangle row-major)
 *   g[i]    += (wp rp) Jp_i + (wd rd) Jd_i
 *   err_p += (wp rp) rp, err_d += (wd rd) rd, usage, n_p (in bounds), n_d (with depth), good, bad
 *
 * Banks: the banked accumulator of kernels/common/banked.h, as in the tracking core, with
 * SIM3_NSUM sums and SIM3_LANE_BANKS lane-bank sets; host/reference/sim3/accumulate.py
 * reproduces its fixed combining order bit for bit.
 *
 * Channels  : ch_residual_to_accumulate (sim3_term) in, n_blk blocks per compute unit
 * Memory out: result[cu * SIM3_NSUM + k], k = 0..27 A, 28..34 g, 35 err_p, 36 err_d, 37 usage,
 *             38 n_p, 39 n_d, 40 good, 41 bad (raw sums; the host divides by n_p + n_d)
 *             flags[(cu * n_blk + i) * SIM3_UNROLL + lane] = flags of that keypoint
 * Arguments : n_blk, result, flags
 * Parameters: SIM3_BANKS, SIM3_UNROLL, SIM3_CU
 */
#include "sim3/channels.h"
#define LSD_BANKED_NSUM SIM3_NSUM
#define LSD_BANKED_LANE_BANKS SIM3_LANE_BANKS
#include "common/banked.h"

static inline void sim3_jacobians(const sim3_term t, vfloat Jp[7], vfloat Jd[7])
{
    const vfloat iz = 1.0f / t.z;
    const vfloat nx = t.x * iz;
    const vfloat ny = t.y * iz;
    const vfloat zero = (vfloat)0.0f;
    Jp[0] = t.gx * iz;
    Jp[1] = t.gy * iz;
    Jp[2] = -(nx * t.gx + ny * t.gy) * iz;
    Jp[3] = -(nx * ny) * t.gx - (1.0f + ny * ny) * t.gy;
    Jp[4] = (1.0f + nx * nx) * t.gx + (nx * ny) * t.gy;
    Jp[5] = -ny * t.gx + nx * t.gy;
    Jp[6] = zero;
    Jd[0] = zero;
    Jd[1] = zero;
    Jd[2] = iz * iz;
    Jd[3] = ny * iz;
    Jd[4] = -nx * iz;
    Jd[5] = zero;
    Jd[6] = iz;
}

/* Add one block into one lane-bank set. Lanes without a residual add exact zeros. */
static inline void sim3_acc_add(vfloat bank[SIM3_NSUM], const sim3_term t)
{
    const vint inb = (t.flags & SIM3_FLAG_IN_BOUNDS) != 0;
    const vint good = (t.flags & SIM3_FLAG_GOOD) != 0;
    const vint dep = (t.flags & SIM3_FLAG_DEPTH) != 0;
    const vfloat zero = (vfloat)0.0f;
    const vfloat one = (vfloat)1.0f;
    vfloat Jp[7], Jd[7];
    sim3_jacobians(t, Jp, Jd);
    UNROLL_LOOP(7)
    for (int i = 0; i < 7; ++i) {
        Jp[i] = VSEL(zero, Jp[i], inb);
        Jd[i] = VSEL(zero, Jd[i], dep);
    }
    int k = 0;
    UNROLL_LOOP(7)
    for (int i = 0; i < 7; ++i) {
        const vfloat wJpi = t.wp * Jp[i];
        const vfloat wJdi = t.wd * Jd[i];
        UNROLL_LOOP(7)
        for (int j = i; j < 7; ++j) bank[k++] += wJpi * Jp[j] + wJdi * Jd[j];
    }
    const vfloat wrp = t.wp * t.rp;
    const vfloat wrd = t.wd * t.rd;
    UNROLL_LOOP(7)
    for (int i = 0; i < 7; ++i) bank[28 + i] += wrp * Jp[i] + wrd * Jd[i];
    bank[35] += wrp * t.rp;
    bank[36] += wrd * t.rd;
    bank[37] += t.usage;
    bank[38] += VSEL(zero, one, inb);
    bank[39] += VSEL(zero, one, dep);
    bank[40] += VSEL(zero, one, inb & good);
    bank[41] += VSEL(zero, one, inb & ~good);
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void sim3_accumulate(const uint n_blk, __global float *restrict result,
                                  __global uchar *restrict flags
                                  CH_IN(ch_residual_to_accumulate, sim3_term))
{
    CH_OPEN(ch_residual_to_accumulate);
    LSD_BANKED_REDUCE(sim3_term, CH_READ(ch_residual_to_accumulate, t), sim3_acc_add);
    CH_CLOSE_READ(ch_residual_to_accumulate);
}
#endif
