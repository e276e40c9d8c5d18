/* kernels/mapping/lifecycle.cl -- keyframe life-cycle kernels around the mapping pipeline
 * (facts 8.3, 8.4, 8.7). Memory in, memory out; no channels. Pixel index i = y * width + x;
 * records are map_record, row-major, W*H.
 *
 *   map_init_random  NDRange, global size (W, H). For 1 <= x <= w-2, 1 <= y <= h-2 with
 *                    maxgrad > MIN_USE_GRAD (strictly): idepth = sidepth = 0.5 +
 *                    (float)(hash(seed, i) % 100001) / 100000 (uniform on [0.5, 1.5] in steps of
 *                    1e-5), var = svar = 0.125, validity 20, valid 1, the rest 0; every other pixel
 *                    all-zero (invalid). hash: a 32-bit counter hash (map_hash below).
 *   map_init_depth   NDRange, global size (W, H). Where the metric depth is > 0 and finite:
 *                    idepth = sidepth = 1 / depth, var = svar = 1e-4 (VAR_GT_INIT_INITIAL),
 *                    validity 20, valid 1, the rest 0; elsewhere all-zero. Dense, no gradient test.
 *   map_propagate    single work-item (global size 1). Clears new_records to all-zero, then
 *                    scatters every valid old pixel in row-major order (y outer, x inner; the scan
 *                    order decides collisions) into the new keyframe, with (R, t) = u.r*, u.t*
 *                    mapping OLD keyframe points into the NEW keyframe:
 *                      q = (fxi x + cxi, fyi y + cyi, 1); p_i = ((R_i0 q0 + R_i1 q1) + R_i2) /
 *                      sidepth + t_i; nid = 1 / p_2; un = (p_0 nid) fx + cx; vn = (p_1 nid) fy + cy;
 *                      dropped unless 2.1 < un < w - 3.1 and 2.1 < vn < h - 3.1;
 *                      n = (int)(un + 0.5) + (int)(vn + 0.5) w; g = new_maxgrad[n];
 *                      with u.use_tracking_flags: dropped if tracking_flags[(x>>1) + (w>>1)(y>>1)]
 *                      == 0 || g < 5; else r = interp(new_image, un, vn) - old_image[x, y],
 *                      dropped if r*r / (1600 + (0.25 g) g) > 1 || g < 5;
 *                      r4 = nid / sidepth; r4 *= r4; r4 *= r4; nv = r4 var;
 *                      a valid target T with (T.idepth - nid)^2 > nv + T.var: dropped if
 *                      nid < T.idepth, else T invalidated; an invalid T becomes {valid 1,
 *                      validity = source's, idepth nid, var nv, sidepth = svar = -1, the rest 0};
 *                      a valid T merges: w = nv / (T.var + nv), idepth = w T.idepth + (1 - w) nid,
 *                      var = 1 / (1 / T.var + 1 / nv), validity = min(255, source + T),
 *                      sidepth = svar = -1, blacklisted = next_stereo = 0.
 *   map_scale        NDRange, global size (W, H). For valid pixels idepth, sidepth *= f and
 *                    var, svar *= f * f (the keyframe scale normalisation, facts 8.4 step 6).
 *
 * Arguments : see each kernel. map_propagate takes a map_update built by
 *             host/mapping/update.make_update(camera, T_old_to_new, use_tracking_flags=...):
 *             intrinsics, K^-1, rotation r00..r22 and translation t0..t2 = old -> new, width,
 *             height, use_tracking_flags.
 * Reference : host/reference/mapping/lifecycle.py. Host: host/mapping/lifecycle.py.
 */
#include "mapping/params.h"
#include "common/channels.h" /* mapping/common.h's map_rows uses LSD_CU_ID */
#include "mapping/common.h"

/* A 32-bit counter hash of (seed, idx), uint wrap-around arithmetic. */
static inline uint map_hash(const uint seed, const uint idx)
{
    uint h = idx * 0x9E3779B1u ^ seed;
    h ^= h >> 16;
    h *= 0x85EBCA6Bu;
    h ^= h >> 13;
    h *= 0xC2B2AE35u;
    h ^= h >> 16;
    return h;
}

static inline map_record map_record_zero(void)
{
    map_record r;
    r.valid = 0;
    r.blacklisted = 0;
    r.validity = 0;
    r.opcode = 0;
    r.next_stereo = 0.0f;
    r.idepth = 0.0f;
    r.var = 0.0f;
    r.sidepth = 0.0f;
    r.svar = 0.0f;
    return r;
}

/* A fresh valid hypothesis (idepth = sidepth, var = svar), blacklist, opcode and next 0. */
static inline map_record map_record_init(const float idepth, const float var, const uchar validity)
{
    map_record r = map_record_zero();
    r.valid = 1;
    r.validity = validity;
    r.idepth = idepth;
    r.sidepth = idepth;
    r.var = var;
    r.svar = var;
    return r;
}

__kernel void map_init_random(__global const float *restrict maxgrad, const uint seed,
                              __global map_record *restrict records)
{
    const int x = (int)get_global_id(0);
    const int y = (int)get_global_id(1);
    const int w = (int)get_global_size(0);
    const int h = (int)get_global_size(1);
    const uint i = (uint)y * (uint)w + (uint)x;
    map_record r = map_record_zero();
    if (x >= 1 && x <= w - 2 && y >= 1 && y <= h - 2 && maxgrad[i] > LSD_MIN_USE_GRAD) {
        const float id = 0.5f + (float)(map_hash(seed, i) % 100001u) / 100000.0f;
        r = map_record_init(id, LSD_VAR_RANDOM_INIT_INITIAL, 20);
    }
    records[i] = r;
}

__kernel void map_init_depth(__global const float *restrict depth,
                             __global map_record *restrict records)
{
    const size_t i = get_global_id(1) * get_global_size(0) + get_global_id(0);
    const float d = depth[i];
    map_record r = map_record_zero();
    if (d > 0.0f && isfinite(d)) r = map_record_init(1.0f / d, LSD_VAR_GT_INIT_INITIAL, 20);
    records[i] = r;
}

/* One old pixel's prediction in the new keyframe: returns 0 when it is dropped before the
 * collision test, else 1 with the target index, the new inverse depth and variance. */
static inline int map_propagate_predict(const map_update u, const int x, const int y,
                                        const map_record src,
                                        __global const float *restrict old_image,
                                        __global const float *restrict new_image,
                                        __global const float *restrict new_maxgrad,
                                        __global const uchar *restrict tracking_flags,
                                        int *target, float *nid_out, float *nv_out)
{
    const int w = u.width;
    const int h = u.height;
    const float q0 = u.fxi * (float)x + u.cxi;
    const float q1 = u.fyi * (float)y + u.cyi;
    const float d = src.sidepth;
    const float p0 = ((u.r00 * q0 + u.r01 * q1) + u.r02) / d + u.t0;
    const float p1 = ((u.r10 * q0 + u.r11 * q1) + u.r12) / d + u.t1;
    const float p2 = ((u.r20 * q0 + u.r21 * q1) + u.r22) / d + u.t2;
    const float nid = 1.0f / p2;
    const float un = (p0 * nid) * u.fx + u.cx;
    const float vn = (p1 * nid) * u.fy + u.cy;
    if (!(un > LSD_PROPAGATE_BORDER_LO && vn > LSD_PROPAGATE_BORDER_LO &&
          un < (float)w - LSD_PROPAGATE_BORDER_HI && vn < (float)h - LSD_PROPAGATE_BORDER_HI))
        return 0;
    const int n = (int)(un + 0.5f) + (int)(vn + 0.5f) * w;
    const float g = new_maxgrad[n];
    if (u.use_tracking_flags) {
        if (tracking_flags[(x >> 1) + (w >> 1) * (y >> 1)] == 0 || g < LSD_MIN_USE_GRAD) return 0;
    } else {
        const float r = map_interp(new_image, w, un, vn) - old_image[y * w + x];
        if ((r * r) / (LSD_MAX_DIFF_CONSTANT + LSD_MAX_DIFF_GRAD_MULT * g * g) > 1.0f ||
            g < LSD_MIN_USE_GRAD)
            return 0;
    }
    float r4 = nid / d;
    r4 *= r4;
    r4 *= r4;
    *target = n;
    *nid_out = nid;
    *nv_out = r4 * src.var;
    return 1;
}

__kernel __attribute__((reqd_work_group_size(1, 1, 1)))
void map_propagate(const map_update u, __global const map_record *restrict old_records,
                   __global const float *restrict old_image,
                   __global const float *restrict new_image,
                   __global const float *restrict new_maxgrad,
                   __global const uchar *restrict tracking_flags,
                   __global map_record *restrict new_records)
{
    const int w = u.width;
    const int h = u.height;
    const map_record zero = map_record_zero();
    for (int i = 0; i < w * h; ++i) new_records[i] = zero;
    for (int y = 0; y < h; ++y) {
        for (int x = 0; x < w; ++x) {
            const map_record src = old_records[y * w + x];
            if (!src.valid) continue;
            int n;
            float nid, nv;
            if (!map_propagate_predict(u, x, y, src, old_image, new_image, new_maxgrad,
                                       tracking_flags, &n, &nid, &nv))
                continue;
            map_record t = new_records[n];
            if (t.valid) {
                const float diff = t.idepth - nid;
                if (diff * diff > nv + t.var) {
                    if (nid < t.idepth) continue; /* the new point is farther: occluded */
                    t.valid = 0;                  /* it occludes the target */
                }
            }
            if (!t.valid) {
                t = map_record_zero();
                t.valid = 1;
                t.validity = src.validity;
                t.idepth = nid;
                t.var = nv;
                t.sidepth = -1.0f;
                t.svar = -1.0f;
            } else {
                const float wt = nv / (t.var + nv);
                t.idepth = wt * t.idepth + (1.0f - wt) * nid;
                t.var = 1.0f / (1.0f / t.var + 1.0f / nv);
                t.validity = (uchar)min(255, (int)src.validity + (int)t.validity);
                t.sidepth = -1.0f;
                t.svar = -1.0f;
                t.blacklisted = 0;
                t.next_stereo = 0.0f;
            }
            new_records[n] = t;
        }
    }
}

__kernel void map_scale(const float f, __global map_record *restrict records)
{
    const size_t i = get_global_id(1) * get_global_size(0) + get_global_id(0);
    map_record r = records[i];
    if (r.valid) {
        const float f2 = f * f;
        r.idepth *= f;
        r.sidepth *= f;
        r.var *= f2;
        r.svar *= f2;
        records[i] = r;
    }
}
