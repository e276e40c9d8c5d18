/* kernels/tracking/project.cl -- tracking stage 2: image-frame projection.
 *
 * p' = R p + t with the current estimate T (keyframe -> frame), u = fx (x'/z') + cx,
 * v = fy (y'/z') + cy. A lane is valid iff it is not padding and 1 < u < w-2, 1 < v < h-2
 * (facts 4.3; written so that NaN fails). An invalid lane keeps flowing with the safe address
 * (2, 2), so the frame-cache fetch never leaves the image, and with x = y = 0, z = 1, usage 0.
 *
 * Channels  : ch_read_to_project     (track_point)  in,  n_blk blocks per compute unit
 *             ch_project_to_interp   (track_uv)     out, n_blk blocks per compute unit
 *             ch_project_to_residual (track_warped) out, n_blk blocks per compute unit
 * Arguments : n_blk, T (lsd_pose, keyframe -> frame), cam (lsd_camera of the level)
 * Parameters: TRACK_UNROLL, TRACK_CU
 */
#include "tracking/channels.h"
#include "tracking/project.h"

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void track_project(const uint n_blk, const lsd_pose T, const lsd_camera cam
                                CH_IN(ch_read_to_project, track_point)
                                CH_OUT(ch_project_to_interp, track_uv)
                                CH_OUT(ch_project_to_residual, track_warped))
{
    CH_OPEN(ch_read_to_project);
    CH_OPEN(ch_project_to_interp);
    CH_OPEN(ch_project_to_residual);
    PIPELINE_LOOP
    for (uint i = 0; i < n_blk; ++i) {
        track_point p;
        track_uv uv;
        track_warped w;
        CH_READ(ch_read_to_project, p);
        track_project_block(p, T, cam, &uv, &w);
        CH_WRITE(ch_project_to_interp, uv);
        CH_WRITE(ch_project_to_residual, w);
    }
    CH_CLOSE_READ(ch_read_to_project);
    CH_CLOSE_WRITE(ch_project_to_interp);
    CH_CLOSE_WRITE(ch_project_to_residual);
}
#endif
