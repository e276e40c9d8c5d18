/* kernels/sim3/depth.cl -- Sim(3) stage 4: target inverse-depth fetch.
 *
 * For each projected point, the target keyframe's inverse depth and variance at the ROUNDED
 * projected pixel (facts 5): x = (int)(u + 0.5), y = (int)(v + 0.5) (u, v > 1 for valid lanes,
 * so the truncation rounds half up; invalid lanes arrive with the safe address (2, 2)). The
 * point has a depth residual iff it is in bounds and the target's variance there is > 0.
 *
 * Memory in : tgt_idepth[y * width + x], tgt_var[y * width + x]  float, the target keyframe's
 *             inverse-depth pyramid at this level (var <= 0: no depth)
 * Channels  : ch_project_to_depth  (track_uv)   in,  n_blk blocks per compute unit
 *             ch_depth_to_residual (sim3_target) out, n_blk blocks per compute unit
 * Arguments : n_blk, tgt_idepth, tgt_var, width
 * Parameters: SIM3_GATHER, SIM3_UNROLL, SIM3_CU
 */
#include "sim3/channels.h"

static inline void sim3_depth_block(__global const float *restrict idepth,
                                    __global const float *restrict var, const int width,
                                    const track_uv uv, sim3_target *d)
{
    const vint xi = VCONVERT(int, uv.u + 0.5f);
    const vint yi = VCONVERT(int, uv.v + 0.5f);
    const vint idx = yi * width + xi;
#if SIM3_GATHER == 0
    int ix[LSD_VEC];
    float di[LSD_VEC], vi[LSD_VEC];
    VSTORE(idx, ix);
    VLANE_LOOP(l) {
        di[l] = idepth[ix[l]];
        vi[l] = var[ix[l]];
    }
    d->idepth = VLOAD(di);
    d->var = VLOAD(vi);
#else
    d->idepth = VGATHERN(LSD_VEC, float, idepth, idx);
    d->var = VGATHERN(LSD_VEC, float, var, idx);
#endif
    d->valid = VMASK01((uv.valid != 0) & (d->var > 0.0f));
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void sim3_depth(const uint n_blk, __global const float *restrict tgt_idepth,
                             __global const float *restrict tgt_var, const int width
                             CH_IN(ch_project_to_depth, track_uv)
                             CH_OUT(ch_depth_to_residual, sim3_target))
{
    CH_OPEN(ch_project_to_depth);
    CH_OPEN(ch_depth_to_residual);
    PIPELINE_LOOP
    for (uint i = 0; i < n_blk; ++i) {
        track_uv uv;
        sim3_target d;
        CH_READ(ch_project_to_depth, uv);
        sim3_depth_block(tgt_idepth, tgt_var, width, uv, &d);
        CH_WRITE(ch_depth_to_residual, d);
    }
    CH_CLOSE_READ(ch_project_to_depth);
    CH_CLOSE_WRITE(ch_depth_to_residual);
}
#endif
