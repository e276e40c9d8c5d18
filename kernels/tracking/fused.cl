/* kernels/tracking/fused.cl -- the fused tracking variant: the same five stage functions composed
 * in one single-work-item kernel, blocks passed in registers instead of channels.
 *
 * Same inputs and outputs as the dataflow pipeline (kernels/tracking/pipeline.cl): keypoints in,
 * per-compute-unit sums and per-keypoint flags out, bit-identical to it. It exists so that a
 * tuning sweep can compare dataflow against fused on the same device.
 *
 * Arguments : kp_xyzd, kp_iv, n_blk, T, cam, aff_a, aff_b, frame, result, flags
 * Parameters: TRACK_BANKS, TRACK_UNROLL, TRACK_FIXED_POINT, TRACK_CU
 */
#define LSD_FUNCTIONS_ONLY
#include "tracking/read.cl"
#include "tracking/project.cl"
#include "tracking/interp.cl"
#include "tracking/residual.cl"
#include "tracking/accumulate.cl"

/* Block `block` of the keypoint buffers through the four stage functions before the sums. */
static inline void track_fused_block(__global const float *restrict kp_xyzd,
                                     __global const float *restrict kp_iv, const size_t block,
                                     const lsd_pose T, const lsd_camera cam, const float aff_a,
                                     const float aff_b,
                                     __global const track_pixel *restrict frame, track_term *t)
{
    track_point p;
    track_attr a;
    track_uv uv;
    track_warped w;
    track_sample s;
    track_read_block(kp_xyzd + block * 4 * TRACK_UNROLL, kp_iv + block * 2 * TRACK_UNROLL, &p, &a);
    track_project_block(p, T, cam, &uv, &w);
    track_interp_block(frame, cam.width, uv, &s);
    track_residual_block(a, w, s, T, cam, aff_a, aff_b, t);
}

STAGE_KERNEL void track_fused(__global const float *restrict kp_xyzd,
                              __global const float *restrict kp_iv, const uint n_blk,
                              const lsd_pose T, const lsd_camera cam, const float aff_a,
                              const float aff_b, __global const track_pixel *restrict frame,
                              __global float *restrict result, __global uchar *restrict flags)
{
    LSD_BANKED_REDUCE(track_term,
                      track_fused_block(kp_xyzd, kp_iv, base + i, T, cam, aff_a, aff_b, frame, &t),
                      track_acc_add);
}
