/* kernels/sim3/read.cl -- Sim(3) stage 1: keypoint read.
 *
 * The tracking core's keypoint read (kernels/tracking/read.h: position (x, y, z, idepth) and
 * (intensity, variance) of the reference keyframe's points), plus the reference keyframe's
 * gradient at each keypoint's pixel, which the ESM gradient of the residual stage needs
 * (facts 5). Padding lanes (idepth == 0) flow through as invalid points.
 *
 * Memory in : blocks of SIM3_UNROLL keypoints, structure of arrays within a block; block
 *             g = cu * n_blk + i covers keypoints g * SIM3_UNROLL + lane:
 *             kp_xyzd[(g * 4 + f) * SIM3_UNROLL + lane], f = x, y, z, idepth (0 = padding)
 *             kp_iv[(g * 2 + f) * SIM3_UNROLL + lane],   f = intensity, variance
 *             kp_grad[(g * 2 + f) * SIM3_UNROLL + lane], f = gx, gy (half central differences)
 * Channels  : ch_read_to_project  (track_point) out, n_blk blocks per compute unit
 *             ch_read_to_residual (sim3_attr)   out, n_blk blocks per compute unit
 * Arguments : n_blk, kp_xyzd, kp_iv, kp_grad
 * Parameters: SIM3_UNROLL, SIM3_CU
 */
#include "sim3/channels.h"
#include "tracking/read.h"

static inline void sim3_read_block(__global const float *restrict xyzd,
                                   __global const float *restrict iv,
                                   __global const float *restrict grad, track_point *p,
                                   sim3_attr *a)
{
    track_attr ta;
    track_read_block(xyzd, iv, p, &ta);
    a->intensity = ta.intensity;
    a->var = ta.var;
    a->idepth = ta.idepth;
    a->gx = VLOAD(grad);
    a->gy = VLOAD(grad + SIM3_UNROLL);
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void sim3_read(const uint n_blk, __global const float *restrict kp_xyzd,
                            __global const float *restrict kp_iv,
                            __global const float *restrict kp_grad
                            CH_OUT(ch_read_to_project, track_point)
                            CH_OUT(ch_read_to_residual, sim3_attr))
{
    CH_OPEN(ch_read_to_project);
    CH_OPEN(ch_read_to_residual);
    const size_t base = (size_t)LSD_CU_ID * n_blk;
    PIPELINE_LOOP
    for (uint i = 0; i < n_blk; ++i) {
        track_point p;
        sim3_attr a;
        sim3_read_block(kp_xyzd + (base + i) * 4 * SIM3_UNROLL,
                        kp_iv + (base + i) * 2 * SIM3_UNROLL,
                        kp_grad + (base + i) * 2 * SIM3_UNROLL, &p, &a);
        CH_WRITE(ch_read_to_project, p);
        CH_WRITE(ch_read_to_residual, a);
    }
    CH_CLOSE_WRITE(ch_read_to_project);
    CH_CLOSE_WRITE(ch_read_to_residual);
}
#endif
