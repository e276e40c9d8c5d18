/* tests/kernels/map_fast_probe.cl -- test-only kernel: the fast-part stage functions fused.
 *
 * tests/mapping/test_subpixel.py builds this file with `-I kernels -w` and the mapping defines.
 * It includes every stage file of the fast part and map_depth with LSD_FUNCTIONS_ONLY, as the
 * lead's fused kernel will (so a clash between their functions breaks this build), and computes
 * the same interpolations two ways:
 *   direct[i] = map_interp_cache(cache, width, x[i], y[i])               (kernels/mapping/common.h)
 *   staged[i] = map_subpixel_group(map_fetch_group(cache, width, group))  lane by lane
 * for n positions (n a multiple of MAP_FAST_UNROLL), single work-item.
 */
#define LSD_FUNCTIONS_ONLY
#include "mapping/generate.cl"
#include "mapping/fetch.cl"
#include "mapping/subpixel.cl"
#include "mapping/lpu.cl"
#include "mapping/depth.cl"

__kernel void map_probe_interp(__global const map_cache_t *restrict cache, const int width,
                               __global const float *restrict xs, __global const float *restrict ys,
                               const int n, __global float *restrict direct,
                               __global float *restrict staged)
{
    for (int i = 0; i < n; ++i) direct[i] = map_interp_cache(cache, width, xs[i], ys[i]);
    for (int i0 = 0; i0 < n; i0 += MAP_FU) {
        map_points pts;
        map_window win;
        map_samples smp;
        pts.x = VLOADN(MAP_FU, xs + i0);
        pts.y = VLOADN(MAP_FU, ys + i0);
        pts.valid = (fvint)1;
        map_fetch_group(cache, width, pts, &win);
        map_subpixel_group(win, &smp);
        VSTOREN(MAP_FU, smp.value, staged + i0);
    }
}
