/* kernels/sim3/project.cl -- Sim(3) stage 2: projection with scale.
 *
 * The tracking core's projection (kernels/tracking/project.h) with the Sim(3) estimate
 * S = (s, R, t) reference -> target passed as the pose (s R, t): p' = s R p + t, u = fx x'/z' + cx,
 * v = fy y'/z' + cy, valid iff not padding and 1 < u < w-2, 1 < v < h-2 (facts 4.3, 5). The
 * projected position goes to two consumers: the frame-cache interpolation and the target-depth
 * fetch (the same element on both channels).
 *
 * Channels  : ch_read_to_project     (track_point)  in,  n_blk blocks per compute unit
 *             ch_project_to_interp   (track_uv)     out, n_blk blocks per compute unit
 *             ch_project_to_depth    (track_uv)     out, n_blk blocks per compute unit
 *             ch_project_to_residual (track_warped) out, n_blk blocks per compute unit
 * Arguments : n_blk, T (lsd_pose holding s R and t), cam (lsd_camera of the level)
 * Parameters: SIM3_UNROLL, SIM3_CU
 */
#include "sim3/channels.h"
#include "tracking/project.h"

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void sim3_project(const uint n_blk, const lsd_pose T, const lsd_camera cam
                               CH_IN(ch_read_to_project, track_point)
                               CH_OUT(ch_project_to_interp, track_uv)
                               CH_OUT(ch_project_to_depth, track_uv)
                               CH_OUT(ch_project_to_residual, track_warped))
{
    CH_OPEN(ch_read_to_project);
    CH_OPEN(ch_project_to_interp);
    CH_OPEN(ch_project_to_depth);
    CH_OPEN(ch_project_to_residual);
    PIPELINE_LOOP
    for (uint i = 0; i < n_blk; ++i) {
        track_point p;
        track_uv uv;
        track_warped w;
        CH_READ(ch_read_to_project, p);
        track_project_block(p, T, cam, &uv, &w);
        CH_WRITE(ch_project_to_interp, uv);
        CH_WRITE(ch_project_to_depth, uv);
        CH_WRITE(ch_project_to_residual, w);
    }
    CH_CLOSE_READ(ch_read_to_project);
    CH_CLOSE_WRITE(ch_project_to_interp);
    CH_CLOSE_WRITE(ch_project_to_depth);
    CH_CLOSE_WRITE(ch_project_to_residual);
}
#endif
