/* kernels/sim3/interp.cl -- Sim(3) stage 3: frame-cache fetch and sub-pixel interpolation.
 *
 * The tracking core's stage unchanged (kernels/tracking/interp.h): the 4x4 window of the target
 * keyframe's image around (u, v), half central differences on the fly, bilinear I, dx, dy; Q8.8
 * frame cache with SIM3_FIXED_POINT = 1.
 *
 * Memory in : frame[y * width + x]  track_pixel, the target keyframe's image at this level
 * Channels  : ch_project_to_interp  (track_uv)     in,  n_blk blocks per compute unit
 *             ch_interp_to_residual (track_sample) out, n_blk blocks per compute unit
 * Arguments : n_blk, frame, width
 * Parameters: SIM3_FIXED_POINT, SIM3_GATHER, SIM3_UNROLL, SIM3_CU
 */
#include "sim3/channels.h"
#include "tracking/interp.h"

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void sim3_interp(const uint n_blk, __global const track_pixel *restrict frame,
                              const int width
                              CH_IN(ch_project_to_interp, track_uv)
                              CH_OUT(ch_interp_to_residual, track_sample))
{
    TRACK_INTERP_STAGE(CH_READ(ch_project_to_interp, uv), CH_WRITE(ch_interp_to_residual, s));
}
#endif
