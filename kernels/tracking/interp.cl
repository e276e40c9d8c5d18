/* kernels/tracking/interp.cl -- tracking stage 3: frame-cache fetch and sub-pixel interpolation.
 *
 * For each projected point, fetch the 4x4 window of the current frame around it (rows y0-1..y0+2,
 * columns x0-1..x0+2 with x0 = floor(u), y0 = floor(v): four row reads of four pixels), compute
 * the half central differences dx, dy of the 4 centre pixels on the fly (facts 3:
 * dx = (I(x+1,y) - I(x-1,y)) / 2) and interpolate I, dx, dy bilinearly at (u, v). Gradients are
 * never precomputed or stored. The in-bounds flag travels with the point; an invalid lane
 * arrives with the safe address (2, 2), is fetched like any other and skipped downstream.
 *
 * Frame cache: TRACK_FIXED_POINT = 1 stores pixels as Q8.8 (ushort, value * 256; exact for the
 * 2x2-mean pyramid of 8-bit images up to level 4). The horizontal pass is exact integer
 * arithmetic with Q0.8 weights (the fraction truncated to 1/256 pixel): values up to 2^24, the
 * vertical pass multiplies them by the Q0.8 row weights in float and scales to float at the end
 * (the thesis's fixed-point cache and interpolation, converted to float for the next unit).
 * TRACK_FIXED_POINT = 0 stores float pixels and interpolates in float.
 *
 * Memory in : frame[y * width + x]  track_pixel, the current frame at this pyramid level
 * Channels  : ch_project_to_interp  (track_uv)     in,  n_blk blocks per compute unit
 *             ch_interp_to_residual (track_sample) out, n_blk blocks per compute unit
 * Arguments : n_blk, frame, width
 * Parameters: TRACK_FIXED_POINT, TRACK_UNROLL, TRACK_CU
 */
#include "tracking/channels.h"
#include "tracking/interp.h"

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void track_interp(const uint n_blk, __global const track_pixel *restrict frame,
                               const int width
                               CH_IN(ch_project_to_interp, track_uv)
                               CH_OUT(ch_interp_to_residual, track_sample))
{
    TRACK_INTERP_STAGE(CH_READ(ch_project_to_interp, uv), CH_WRITE(ch_interp_to_residual, s));
}
#endif
