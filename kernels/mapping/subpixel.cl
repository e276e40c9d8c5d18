/* kernels/mapping/subpixel.cl -- mapping fast part 3: sub-pixel intensity of every sample.
 *
 * Bilinear interpolation of the 2x2 window from fetch.cl, the same value as map_interp_cache
 * (kernels/mapping/common.h) at the same position, bit for bit:
 *   float (MAP_FIXED_POINT 0): LSD-SLAM's formula, sums left to right,
 *       dxdy = fx * fy;
 *       value = dxdy * p11 + (dy - dxdy) * p10 + (dx - dxdy) * p01 + (1 - dx - dy + dxdy) * p00
 *       with dx = fx, dy = fy;
 *   Q8.8 (MAP_FIXED_POINT 1): an exact integer horizontal pass with the Q0.8 weights,
 *       h0 = (256 - ax) p00 + ax p01, h1 = (256 - ax) p10 + ax p11 (< 2^24),
 *       value = ((float)(256 - ay) * (float)h0 + (float)ay * (float)h1) * 2^-24.
 * valid is copied (padding lanes get a value too; the LPU ignores them).
 *
 * Channels  : ch_fetch_to_subpixel (map_window)  in,  groups until the end group (valid < 0)
 *             ch_subpixel_to_lpu   (map_samples) out, one group per window, the end group included
 * Arguments : u (map_update: width, height), bands (bound the loop, as in generate.cl)
 * Parameters: MAP_FAST_UNROLL, MAP_FIXED_POINT, MAP_CU
 *
 * Function for a fused kernel: map_subpixel_group(window, &samples).
 */
#include "mapping/channels.h"
#include "mapping/common.h"

static inline void map_subpixel_group(const map_window w, map_samples *s)
{
#if MAP_FIXED_POINT
    const fvint bx = 256 - w.fx;
    const fvint h0 = bx * w.p00 + w.fx * w.p01;
    const fvint h1 = bx * w.p10 + w.fx * w.p11;
    s->value = (VCONVERTN(float, MAP_FU, 256 - w.fy) * VCONVERTN(float, MAP_FU, h0) +
                VCONVERTN(float, MAP_FU, w.fy) * VCONVERTN(float, MAP_FU, h1)) *
               (1.0f / 16777216.0f);
#else
    const fvfloat dx = w.fx;
    const fvfloat dy = w.fy;
    const fvfloat dxdy = dx * dy;
    s->value = dxdy * w.p11 + (dy - dxdy) * w.p10 + (dx - dxdy) * w.p01 +
               (1.0f - dx - dy + dxdy) * w.p00;
#endif
    s->valid = w.valid;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_subpixel(const map_update u, __global const int *restrict bands
                               CH_IN(ch_fetch_to_subpixel, map_window)
                               CH_OUT(ch_subpixel_to_lpu, map_samples))
{
    int r0, r1;
    map_rows(bands, 1, u.height, &r0, &r1);
    const int limit = (r1 - r0) * u.width * ((MAP_MAX_SAMPLES + MAP_FU - 1) / MAP_FU) + 1;
    CH_OPEN(ch_fetch_to_subpixel);
    CH_OPEN(ch_subpixel_to_lpu);
    PIPELINE_LOOP
    for (int it = 0; it < limit; ++it) {
        map_window w;
        map_samples s;
        CH_READ(ch_fetch_to_subpixel, w);
        map_subpixel_group(w, &s);
        CH_WRITE(ch_subpixel_to_lpu, s);
        if (any(w.valid)) break; /* any() tests the sign bits: the end group */
    }
    CH_CLOSE_READ(ch_fetch_to_subpixel);
    CH_CLOSE_WRITE(ch_subpixel_to_lpu);
}
#endif
