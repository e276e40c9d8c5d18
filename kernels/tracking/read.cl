/* kernels/tracking/read.cl -- tracking stage 1: keypoint read (the thesis's input units).
 *
 * Streams the valid keypoints of one keyframe pyramid level, the thesis's 5-vector split over two
 * input units: position (x, y, z) in the keyframe camera frame, and (intensity, variance).
 *
 * Memory in : blocks of TRACK_UNROLL keypoints, structure of arrays within a block; block
 *             g = cu * n_blk + i covers keypoints g * TRACK_UNROLL + lane:
 *             kp_xyzd[(g * 4 + f) * TRACK_UNROLL + lane], f = x, y, z, idepth (0 = padding)
 *             kp_iv[(g * 2 + f) * TRACK_UNROLL + lane],   f = keyframe intensity, variance
 * Channels  : ch_read_to_project  (track_point)  n_blk blocks per compute unit, keypoint order
 *             ch_read_to_residual (track_attr)   n_blk blocks per compute unit, same order
 * Arguments : n_blk  blocks per compute unit (the host pads the last partition with idepth == 0
 *                    lanes, which flow through as invalid points)
 * Parameters: TRACK_UNROLL, TRACK_CU (kernels/tracking/params.h)
 */
#include "tracking/channels.h"
#include "tracking/read.h"

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void track_read(__global const float *restrict kp_xyzd,
                             __global const float *restrict kp_iv, const uint n_blk
                             CH_OUT(ch_read_to_project, track_point)
                             CH_OUT(ch_read_to_residual, track_attr))
{
    CH_OPEN(ch_read_to_project);
    CH_OPEN(ch_read_to_residual);
    const size_t base = (size_t)LSD_CU_ID * n_blk;
    PIPELINE_LOOP
    for (uint i = 0; i < n_blk; ++i) {
        track_point p;
        track_attr a;
        track_read_block(kp_xyzd + (base + i) * 4 * TRACK_UNROLL,
                         kp_iv + (base + i) * 2 * TRACK_UNROLL, &p, &a);
        CH_WRITE(ch_read_to_project, p);
        CH_WRITE(ch_read_to_residual, a);
    }
    CH_CLOSE_WRITE(ch_read_to_project);
    CH_CLOSE_WRITE(ch_read_to_residual);
}
#endif
