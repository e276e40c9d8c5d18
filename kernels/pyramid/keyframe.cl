/* kernels/pyramid/keyframe.cl -- the keyframe inverse-depth pyramid and its keypoints (facts 3, 4.1).
 *
 *   idepth_from_depth    level 0 from a metric depth image (depth-source mode): valid iff
 *                        depth > 0, finite, and maxGrad >= min_grad; idepth = 1/depth,
 *                        var = var_init; invalid pixels get idepth = var = -1
 *   idepth_downsample    level l+1 from level l over the 2x2 children with var > 0:
 *                        idepth = sum(idepth_i / var_i) / sum(1 / var_i),
 *                        var = n / sum(1 / var_i) (the harmonic mean, as LSD-SLAM); none -> -1, -1
 *   keypoints_build      single work-item: the level's keypoints in row-major order, pixels
 *                        1 <= x <= w-2, 1 <= y <= h-2 with var > 0 and idepth != 0, written in
 *                        the tracking core's blocked layout (blocks of LANES keypoints, structure
 *                        of arrays: x, y, z, idepth | intensity, var) with p = (1/idepth)
 *                        ((x - cx)/fx, (y - cy)/fy, 1); slots past the count up to `capacity`
 *                        are zeroed (padding); count[0] = number of keypoints.
 *
 * Reference: host/reference/pyramid.py. Launchers: host/pyramid.py. Test: tests/test_pyramid.py.
 */
#include "common/types.h"

__kernel void idepth_from_depth(__global const float *restrict depth,
                                __global const float *restrict max_grad, const float min_grad,
                                const float var_init, __global float *restrict idepth,
                                __global float *restrict var)
{
    const size_t i = get_global_id(1) * get_global_size(0) + get_global_id(0);
    const float d = depth[i];
    const int valid = (d > 0.0f) && isfinite(d) && (max_grad[i] >= min_grad);
    idepth[i] = valid ? 1.0f / d : -1.0f;
    var[i] = valid ? var_init : -1.0f;
}

__kernel void idepth_downsample(__global const float *restrict src_idepth,
                                __global const float *restrict src_var, const int src_width,
                                __global float *restrict dst_idepth, __global float *restrict dst_var)
{
    const int x = (int)get_global_id(0);
    const int y = (int)get_global_id(1);
    const int w = (int)get_global_size(0);
    const size_t s = (size_t)(2 * y) * src_width + 2 * x;
    const size_t idx[4] = {s, s + 1, s + src_width, s + src_width + 1};
    float sum_w = 0.0f, sum_wd = 0.0f;
    int n = 0;
    for (int k = 0; k < 4; ++k) {
        const float v = src_var[idx[k]];
        if (v > 0.0f) {
            const float iv = 1.0f / v;
            sum_w += iv;
            sum_wd += src_idepth[idx[k]] * iv;
            ++n;
        }
    }
    const size_t o = (size_t)y * w + x;
    dst_idepth[o] = n ? sum_wd / sum_w : -1.0f;
    dst_var[o] = n ? (float)n / sum_w : -1.0f;
}

__kernel __attribute__((reqd_work_group_size(1, 1, 1)))
void keypoints_build(__global const float *restrict idepth, __global const float *restrict var,
                     __global const float *restrict image, const lsd_camera cam, const int lanes,
                     const uint capacity, __global float *restrict xyzd,
                     __global float *restrict iv, __global int *restrict pixel,
                     __global uint *restrict count)
{
    uint n = 0;
    const float ifx = 1.0f / cam.fx;
    const float ify = 1.0f / cam.fy;
    for (int y = 1; y < cam.height - 1; ++y) {
        for (int x = 1; x < cam.width - 1; ++x) {
            const size_t i = (size_t)y * cam.width + x;
            const float d = idepth[i];
            const float v = var[i];
            if (!(v > 0.0f) || d == 0.0f) continue;
            const float z = 1.0f / d;
            const uint blk = n / (uint)lanes, lane = n % (uint)lanes;
            __global float *p = xyzd + (size_t)blk * 4 * lanes + lane;
            p[0] = ((float)x - cam.cx) * ifx * z;
            p[lanes] = ((float)y - cam.cy) * ify * z;
            p[2 * lanes] = z;
            p[3 * lanes] = d;
            __global float *a = iv + (size_t)blk * 2 * lanes + lane;
            a[0] = image[i];
            a[lanes] = v;
            pixel[n] = (int)i;
            ++n;
        }
    }
    for (uint k = n; k < capacity; ++k) {
        const uint blk = k / (uint)lanes, lane = k % (uint)lanes;
        for (int f = 0; f < 4; ++f) xyzd[((size_t)blk * 4 + f) * lanes + lane] = 0.0f;
        for (int f = 0; f < 2; ++f) iv[((size_t)blk * 2 + f) * lanes + lane] = 0.0f;
    }
    count[0] = n;
}
