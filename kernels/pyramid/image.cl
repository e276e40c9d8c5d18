/* kernels/pyramid/image.cl -- per-frame image pyramid (facts 3), NDRange kernels.
 *
 * These are support kernels around the dataflow cores: plain per-pixel NDRange kernels, one
 * work-item per output pixel, global size (width, height) of the output. They run once per
 * frame and level, not inside the LM loop.
 *
 *   pyramid_from_u8     level 0: 8-bit grey -> float 0..255
 *   pyramid_downsample  level l+1 = 2x2 box mean of level l: 0.25 (a + b + c + d)
 *   pyramid_to_fixed    float -> Q8.8 ushort, round(v * 256) clamped to 0..65535 (exact for the
 *                       pyramid of an 8-bit image up to level 4)
 *   pyramid_gradient    |grad I| with half central differences, 0 on the one-pixel border
 *   pyramid_max_gradient  3x3 maximum of |grad I| (maxGradients), 0 on the one-pixel border
 *
 * Reference: host/reference/pyramid.py. Launchers: host/pyramid.py. Test: tests/test_pyramid.py.
 */
#include "common/types.h"

__kernel void pyramid_from_u8(__global const uchar *restrict src, __global float *restrict dst)
{
    const size_t i = get_global_id(1) * get_global_size(0) + get_global_id(0);
    dst[i] = (float)src[i];
}

__kernel void pyramid_downsample(__global const float *restrict src, const int src_width,
                                 __global float *restrict dst)
{
    const int x = (int)get_global_id(0);
    const int y = (int)get_global_id(1);
    const int w = (int)get_global_size(0);
    __global const float *s = src + (size_t)(2 * y) * src_width + 2 * x;
    dst[(size_t)y * w + x] = 0.25f * (s[0] + s[1] + s[src_width] + s[src_width + 1]);
}

__kernel void pyramid_to_fixed(__global const float *restrict src, __global ushort *restrict dst)
{
    const size_t i = get_global_id(1) * get_global_size(0) + get_global_id(0);
    /* clamp(rint(v), 0, 65535) inline: PoCL 3.0 calls library functions for rint and clamp
     * (measured 1 ms for 640x480, 0.06 ms this way). Clamping first and rounding after is the
     * same (both monotone, the bounds integers); on [0, 65535] adding and subtracting 2^23
     * rounds to the nearest integer, ties to even, exactly as rint (FP_CONTRACT is off). NaN
     * gives 0. */
    const float x = src[i] * 256.0f;
    const float c = !(x > 0.0f) ? 0.0f : (x > 65535.0f ? 65535.0f : x);
    dst[i] = (ushort)((c + 8388608.0f) - 8388608.0f);
}

__kernel void pyramid_gradient(__global const float *restrict img, __global float *restrict mag)
{
    const int x = (int)get_global_id(0);
    const int y = (int)get_global_id(1);
    const int w = (int)get_global_size(0);
    const int h = (int)get_global_size(1);
    const size_t i = (size_t)y * w + x;
    if (x < 1 || y < 1 || x > w - 2 || y > h - 2) {
        mag[i] = 0.0f;
        return;
    }
    const float gx = 0.5f * (img[i + 1] - img[i - 1]);
    const float gy = 0.5f * (img[i + w] - img[i - w]);
    mag[i] = sqrt(gx * gx + gy * gy);
}

__kernel void pyramid_max_gradient(__global const float *restrict mag, __global float *restrict out)
{
    const int x = (int)get_global_id(0);
    const int y = (int)get_global_id(1);
    const int w = (int)get_global_size(0);
    const int h = (int)get_global_size(1);
    const size_t i = (size_t)y * w + x;
    if (x < 1 || y < 1 || x > w - 2 || y > h - 2) {
        out[i] = 0.0f;
        return;
    }
    float m = 0.0f;
    for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) m = fmax(m, mag[i + dy * w + dx]);
    out[i] = m;
}
