/* kernels/mapping/fetch.cl -- mapping fast part 2: the reference-frame cache request handler.
 *
 * For each sample position (x, y) of a group: ix = (int)x, iy = (int)y (x, y >= 0, so this is
 * floor) and the 2x2 window p00 = ref(ix, iy), p01 = ref(ix + 1, iy), p10 = ref(ix, iy + 1),
 * p11 = ref(ix + 1, iy + 1) (pRC: row offset R, column offset C), with the fraction
 *   float cache (MAP_FIXED_POINT 0): fx = x - (float)ix, fy = y - (float)iy;
 *   Q8.8 cache  (MAP_FIXED_POINT 1): pixels as ints, fx = (int)((x - (float)ix) * 256.0f) (Q0.8,
 *                                    truncated), fy likewise.
 * valid is copied. Padding lanes (valid 0) and the end group (positions (8, 8)) are fetched like
 * any other lane: their positions are in bounds. Every position must satisfy 0 <= x < w - 1,
 * 0 <= y < h - 1 (the epipolar stage keeps scans 7 px inside the image).
 *
 * Memory in : ref_cache[y * width + x]  map_cache_t (float, or Q8.8 ushort), the reference frame
 * Channels  : ch_generate_to_fetch (map_points) in,  groups until the end group (any lane valid < 0)
 *             ch_fetch_to_subpixel (map_window) out, one window per group, the end group included
 *             (its valid lanes stay -1)
 * Arguments : u (map_update: width, height), bands (bound the loop, as in generate.cl), ref_cache
 * Parameters: MAP_FAST_UNROLL, MAP_FIXED_POINT, MAP_CU
 *
 * Function for a fused kernel: map_fetch_group(ref_cache, width, points, &window).
 */
#include "mapping/channels.h"
#include "mapping/common.h"

static inline void map_fetch_group(__global const map_cache_t *restrict ref, const int width,
                                   const map_points pts, map_window *win)
{
    const fvint ix = VCONVERTN(int, MAP_FU, pts.x); /* round towards zero, as (int) */
    const fvint iy = VCONVERTN(int, MAP_FU, pts.y);
    VTYPEN(MAP_CACHE_T, MAP_FU) q00, q01, q10, q11; /* two row reads of two pixels per lane */
    MAP_GATHER_WINDOW(MAP_FU, ref, width, ix, iy, q00, q01, q10, q11);
    const fvfloat fx = pts.x - VCONVERTN(float, MAP_FU, ix);
    const fvfloat fy = pts.y - VCONVERTN(float, MAP_FU, iy);
#if MAP_FIXED_POINT
    win->p00 = VCONVERTN(int, MAP_FU, q00);
    win->p01 = VCONVERTN(int, MAP_FU, q01);
    win->p10 = VCONVERTN(int, MAP_FU, q10);
    win->p11 = VCONVERTN(int, MAP_FU, q11);
    win->fx = VCONVERTN(int, MAP_FU, fx * 256.0f); /* truncation, as (int) */
    win->fy = VCONVERTN(int, MAP_FU, fy * 256.0f);
#else
    win->p00 = q00;
    win->p01 = q01;
    win->p10 = q10;
    win->p11 = q11;
    win->fx = fx;
    win->fy = fy;
#endif
    win->valid = pts.valid;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_fetch(const map_update u, __global const int *restrict bands,
                            __global const map_cache_t *restrict ref_cache
                            CH_IN(ch_generate_to_fetch, map_points)
                            CH_OUT(ch_fetch_to_subpixel, map_window))
{
    int r0, r1;
    map_rows(bands, 1, u.height, &r0, &r1);
    /* the groups of at most one job per pixel, and the end group */
    const int limit = (r1 - r0) * u.width * ((MAP_MAX_SAMPLES + MAP_FU - 1) / MAP_FU) + 1;
    CH_OPEN(ch_generate_to_fetch);
    CH_OPEN(ch_fetch_to_subpixel);
    PIPELINE_LOOP
    for (int it = 0; it < limit; ++it) {
        map_points pts;
        map_window win;
        CH_READ(ch_generate_to_fetch, pts);
        map_fetch_group(ref_cache, u.width, pts, &win);
        CH_WRITE(ch_fetch_to_subpixel, win);
        if (any(pts.valid)) break; /* any() tests the sign bits: the end group */
    }
    CH_CLOSE_READ(ch_generate_to_fetch);
    CH_CLOSE_WRITE(ch_fetch_to_subpixel);
}
#endif
