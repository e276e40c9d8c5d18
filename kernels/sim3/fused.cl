/* kernels/sim3/fused.cl -- the fused Sim(3) variant: the same six stage functions composed in
 * one single-work-item kernel, blocks passed in registers instead of channels.
 *
 * Same inputs and outputs as the dataflow pipeline (kernels/sim3/pipeline.cl), bit-identical to
 * it.
 *
 * Arguments : n_blk, kp_xyzd, kp_iv, kp_grad, T, Q, cam, frame, tgt_idepth, tgt_var, result,
 *             flags
 * Parameters: SIM3_BANKS, SIM3_UNROLL, SIM3_FIXED_POINT, SIM3_GATHER, SIM3_CU
 */
#define LSD_FUNCTIONS_ONLY
#include "sim3/read.cl"
#include "sim3/project.cl"
#include "sim3/interp.cl"
#include "sim3/depth.cl"
#include "sim3/residual.cl"
#include "sim3/accumulate.cl"

/* Block `block` of the keypoint buffers through the five stage functions before the sums. */
static inline void sim3_fused_block(__global const float *restrict kp_xyzd,
                                    __global const float *restrict kp_iv,
                                    __global const float *restrict kp_grad, const size_t block,
                                    const lsd_pose T, const sim3_roll Q, const lsd_camera cam,
                                    __global const track_pixel *restrict frame,
                                    __global const float *restrict tgt_idepth,
                                    __global const float *restrict tgt_var, sim3_term *t)
{
    track_point p;
    sim3_attr a;
    track_uv uv;
    track_warped w;
    track_sample s;
    sim3_target d;
    sim3_read_block(kp_xyzd + block * 4 * SIM3_UNROLL, kp_iv + block * 2 * SIM3_UNROLL,
                    kp_grad + block * 2 * SIM3_UNROLL, &p, &a);
    track_project_block(p, T, cam, &uv, &w);
    track_interp_block(frame, cam.width, uv, &s);
    sim3_depth_block(tgt_idepth, tgt_var, cam.width, uv, &d);
    sim3_residual_block(a, w, s, d, T, Q, cam, t);
}

STAGE_KERNEL void sim3_fused(const uint n_blk, __global const float *restrict kp_xyzd,
                             __global const float *restrict kp_iv,
                             __global const float *restrict kp_grad, const lsd_pose T,
                             const sim3_roll Q, const lsd_camera cam,
                             __global const track_pixel *restrict frame,
                             __global const float *restrict tgt_idepth,
                             __global const float *restrict tgt_var,
                             __global float *restrict result, __global uchar *restrict flags)
{
    LSD_BANKED_REDUCE(sim3_term,
                      sim3_fused_block(kp_xyzd, kp_iv, kp_grad, base + i, T, Q, cam, frame,
                                       tgt_idepth, tgt_var, &t),
                      sim3_acc_add);
}
