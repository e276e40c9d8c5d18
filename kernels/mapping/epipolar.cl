/* kernels/mapping/epipolar.cl -- mapping stage 3.3: epipolar line and 5-point unit (depth 1).
 *
 * For every pixel whose action is CREATE or UPDATE (facts 7.4, 7.5 steps 1-6), in float32 and in
 * this order (design section 3.3; FP_CONTRACT is off, host/reference/mapping/epipolar.py mirrors
 * every operation):
 *   1. makeAndCheckEPL: the epipolar direction e from the reference camera centre c = (c0, c1, c2);
 *      NaN, |e|^2 < 1, (g.e)^2 / |e|^2 < 4 or that over |g|^2 < 0.09 (g = raw gx, gy)
 *      -> CODE_EPL; e normalised to 1 px.
 *   2. the inverse-depth interval: CREATE [0, 1, 20]; UPDATE sidepth -+ 2 sqrt(svar) clamped to
 *      [0, 20], prior sidepth.
 *   3. pInf = K R K^-1 (x, y, 1), lambda = (pInf_2 / prior + kt_2) prior.
 *   4. the keyframe samples x +- 2 e lambda inside (0, w-2) x (0, h-2) and 0.7 < lambda < 1.4,
 *      else CODE_OOB.
 *   5. keyframe samples K_-2 .. K_+2 at (x, y) + k lambda e through map_interp_cache (computed
 *      after step 9, only for the lanes that passed every check: they decide nothing).
 *   6. near end pClose (max idepth, moved in front of the camera if behind), far end pFar (min
 *      idepth): pFar behind or max < min -> CODE_OOB; NaN -> CODE_ARITH.
 *   7. L = |pClose - pFar| (not > 0 or inf -> CODE_ARITH), cropped to 30 px, unit step, one step
 *      of extension at each end, padded to 3 px when shorter.
 *   8. pFar inside [7, w-7] x [7, h-7] or CODE_OOB; pClose slid back onto that box (x, then y)
 *      when outside, and then still outside or shorter than 8 px -> CODE_OOB.
 *   9. n: scan steps i = 0, 1, ... at pFar + (float)i * inc while inc has not passed pClose (step 0
 *      always); more than MAP_MAX_STEPS -> CODE_ARITH.
 *  10. grad_along = sum of the squared differences of the K samples / lambda^2.
 *  Then (beyond LSD-SLAM) the job's K samples are mapped through the reference frame's brightness
 *      against the keyframe, a K + b with (a, b) = (u.aff_a, u.aff_b) from tracking's affine
 *      model (docs/photometric.md), so the SSD compares like with like; grad_along keeps the
 *      keyframe's own samples. (1, 0) leaves K bit for bit (1 * x == x, x + 0 == x).
 * A pixel that passes everything gets code CODE_SCAN and one map_job {pFar, inc, K, n}.
 * Other actions get CODE_NONE. Lanes that do not scan carry zeros in every field computed here
 * (epx, epy, lambda, epl_length, sx, sy, grad_along).
 *
 * Channels  : ch_check_to_epipolar    (map_checked) in,  rows [r0, r1) = map_rows(bands, 1),
 *                                                        row-major blocks
 *             ch_epipolar_to_generate (map_job)     out, one job per CODE_SCAN pixel, in pixel
 *                                                        order (blocks in order, lanes in order),
 *                                                        then one end job (all zeros, n == 0)
 *             ch_epipolar_to_depth    (map_epl)     out, one block per input block, same order
 * Arguments : u (map_update), bands (2 ints per compute unit), kf_cache (keyframe level-0 image
 *             as map_cache_t: float, or Q8.8 ushort when MAP_FIXED_POINT)
 * Parameters: MAP_UNROLL, MAP_CU, MAP_FIXED_POINT
 *
 * Function API (the fused kernel): map_epipolar_block(c, row, bx, u, kf_cache, &e, &jobs) fills
 * the map_epl block and the block's jobs as lanes (map_job_lanes: n[l] == 0, no job for lane l,
 * its other fields unspecified); map_job_of(&jobs, l) is lane l's map_job;
 * map_epipolar_end_job() is the end marker.
 */
#include "mapping/channels.h"
#include "mapping/common.h"

/* The lanes still pending where `cond` holds fail with `failure` and stop pending. */
static inline void map_epl_fail(vint *code, vint *pending, const vint cond, const int failure)
{
    const vint f = *pending & cond;
    *code = VSEL(*code, (vint)failure, f);
    *pending = VSEL(*pending, (vint)0, f);
}

/* mask: (x, y) is not strictly inside the sampling box (lo, hx) x (lo, hy) */
static inline vint map_epl_outside(const vfloat x, const vfloat y, const float lo, const float hx,
                                   const float hy)
{
    return (x <= lo) | (x >= hx) | (y <= lo) | (y >= hy);
}



/* the fields of the block that pass through, and the codes */
static inline void map_epl_pass(const map_checked c, const vint code, map_epl *e)
{
    e->h = c.h;
    e->maxgrad = c.maxgrad;
    e->gx = c.gx;
    e->gy = c.gy;
    e->action = c.action;
    e->code = code;
}

/* the jobs of a block, one lane each (structure of arrays, written by vector stores) */
typedef struct {
    float px[LSD_VEC], py[LSD_VEC], sx[LSD_VEC], sy[LSD_VEC], k[5][LSD_VEC];
    int n[LSD_VEC];
} map_job_lanes;

static inline map_job map_job_of(const map_job_lanes *j, const int l)
{
    map_job job;
    job.px = j->px[l];
    job.py = j->py[l];
    job.sx = j->sx[l];
    job.sy = j->sy[l];
    for (int m = 0; m < 5; ++m) job.k[m] = j->k[m][l];
    job.n = j->n[l];
    return job;
}

/* The outputs of a block with no lane left to scan (step 11 for non-scanning lanes: the codes,
 * zeros in every field computed here, no jobs). */
static inline void map_epl_no_scan(const map_checked c, const vint code, map_epl *e,
                                   map_job_lanes *jobs)
{
    const vfloat zero = (vfloat)0.0f;
    map_epl_pass(c, code, e);
    e->epx = e->epy = e->lambda = e->epl_length = e->sx = e->sy = e->grad_along = zero;
    VSTORE((vint)0, jobs->n);
}

static inline map_job map_epipolar_end_job(void)
{
    map_job j;
    j.px = 0.0f;
    j.py = 0.0f;
    j.sx = 0.0f;
    j.sy = 0.0f;
    for (int m = 0; m < 5; ++m) j.k[m] = 0.0f;
    j.n = 0;
    return j;
}

static inline void map_epipolar_block(const map_checked c, const int row, const int bx,
                                      const map_update u,
                                      __global const map_cache_t *restrict kf_cache, map_epl *e,
                                      map_job_lanes *jobs)
{
    const int x0 = bx * MAP_UNROLL;
    const vfloat xf = VCONVERT(float, map_lane_x(x0));
    const vfloat yf = (vfloat)(float)row;
    vint pending = (c.action == MAP_ACT_CREATE) | (c.action == MAP_ACT_UPDATE);
    vint code = VSEL((vint)MAP_CODE_NONE, (vint)MAP_CODE_SCAN, pending);
    if (!VANY(pending)) { /* no lane attempts stereo */
        map_epl_no_scan(c, code, e, jobs);
        return;
    }

    /* 1. makeAndCheckEPL */
    vfloat epx = -u.fx * u.c0 + u.c2 * (xf - u.cx);
    vfloat epy = -u.fy * u.c1 + u.c2 * (yf - u.cy);
    map_epl_fail(&code, &pending, VISNAN(epx + epy), MAP_CODE_EPL);
    const vfloat lsq = epx * epx + epy * epy;
    map_epl_fail(&code, &pending, lsq < LSD_MIN_EPL_LENGTH_SQUARED, MAP_CODE_EPL);
    vfloat g = c.gx * epx + c.gy * epy;
    g = g * g / lsq;
    map_epl_fail(&code, &pending, g < LSD_MIN_EPL_GRAD_SQUARED, MAP_CODE_EPL);
    map_epl_fail(&code, &pending, g / (c.gx * c.gx + c.gy * c.gy) < LSD_MIN_EPL_ANGLE_SQUARED,
                 MAP_CODE_EPL);
    if (!VANY(pending)) { /* every lane failed the line check (a common case): skip the rest */
        map_epl_no_scan(c, code, e, jobs);
        return;
    }
    const vfloat fac = LSD_GRADIENT_SAMPLE_DIST / sqrt(lsq);
    epx = epx * fac;
    epy = epy * fac;

    /* 2. inverse-depth interval */
    const vint create = c.action == MAP_ACT_CREATE;
    const vfloat sv = sqrt(c.h.svar);
    vfloat mn = c.h.sidepth - sv * LSD_STEREO_EPL_VAR_FAC;
    vfloat mx = c.h.sidepth + sv * LSD_STEREO_EPL_VAR_FAC;
    mn = VSEL(mn, (vfloat)0.0f, mn < 0.0f);
    mx = VSEL(mx, (vfloat)LSD_MAX_IDEPTH_SEARCH, mx > LSD_MAX_IDEPTH_SEARCH);
    mn = VSEL(mn, (vfloat)0.0f, create);
    mx = VSEL(mx, (vfloat)LSD_MAX_IDEPTH_SEARCH, create);
    const vfloat prior = VSEL(c.h.sidepth, (vfloat)1.0f, create);

    /* 3. point at infinity and rescale factor */
    const vfloat q0 = u.fxi * xf + u.cxi;
    const vfloat q1 = u.fyi * yf + u.cyi;
    const vfloat pinf0 = (u.kr00 * q0 + u.kr01 * q1) + u.kr02 * 1.0f;
    const vfloat pinf1 = (u.kr10 * q0 + u.kr11 * q1) + u.kr12 * 1.0f;
    const vfloat pinf2 = (u.kr20 * q0 + u.kr21 * q1) + u.kr22 * 1.0f;
    const vfloat lambda = (pinf2 / prior + u.kt2) * prior;

    /* 4. keyframe sample points in bounds, rescale factor in range */
    const vfloat ex2 = 2.0f * epx;
    const vfloat ey2 = 2.0f * epy;
    const vfloat first_x = xf - ex2 * lambda;
    const vfloat first_y = yf - ey2 * lambda;
    const vfloat last_x = xf + ex2 * lambda;
    const vfloat last_y = yf + ey2 * lambda;
    const float wb = (float)(u.width - 2);
    const float hb = (float)(u.height - 2);
    map_epl_fail(&code, &pending,
                 (first_x <= 0.0f) | (first_x >= wb) | (first_y <= 0.0f) | (first_y >= hb) |
                     (last_x <= 0.0f) | (last_x >= wb) | (last_y <= 0.0f) | (last_y >= hb),
                 MAP_CODE_OOB);
    map_epl_fail(&code, &pending, !((lambda > LSD_MIN_EPL_LAMBDA) & (lambda < LSD_MAX_EPL_LAMBDA)),
                 MAP_CODE_OOB);

    /* 5. (the keyframe samples: after step 9, for the lanes still pending) */
    if (!VANY(pending)) {
        map_epl_no_scan(c, code, e, jobs);
        return;
    }

    /* 6. near and far end of the search segment in the reference frame */
    vfloat pc0 = pinf0 + u.kt0 * mx;
    vfloat pc1 = pinf1 + u.kt1 * mx;
    vfloat pc2 = pinf2 + u.kt2 * mx;
    mx = VSEL(mx, (LSD_MIN_EPL_POINT_DEPTH - pinf2) / u.kt2, pc2 < LSD_MIN_EPL_POINT_DEPTH);
    pc0 = pinf0 + u.kt0 * mx;
    pc1 = pinf1 + u.kt1 * mx;
    pc2 = pinf2 + u.kt2 * mx;
    vfloat pcx = pc0 / pc2;
    vfloat pcy = pc1 / pc2;
    const vfloat pf0 = pinf0 + u.kt0 * mn;
    const vfloat pf1 = pinf1 + u.kt1 * mn;
    const vfloat pf2 = pinf2 + u.kt2 * mn;
    map_epl_fail(&code, &pending, (pf2 < LSD_MIN_EPL_POINT_DEPTH) | (mx < mn), MAP_CODE_OOB);
    vfloat pfx = pf0 / pf2;
    vfloat pfy = pf1 / pf2;
    map_epl_fail(&code, &pending, VISNAN(pfx + pcx), MAP_CODE_ARITH);

    /* 7. length, crop, unit step, extension, padding */
    vfloat incx = pcx - pfx;
    vfloat incy = pcy - pfy;
    const vfloat len = sqrt(incx * incx + incy * incy);
    map_epl_fail(&code, &pending, (!(len > 0.0f)) | VISINF(len), MAP_CODE_ARITH);
    const vint crop = len > LSD_MAX_EPL_LENGTH_CROP;
    pcx = VSEL(pcx, pfx + incx * LSD_MAX_EPL_LENGTH_CROP / len, crop);
    pcy = VSEL(pcy, pfy + incy * LSD_MAX_EPL_LENGTH_CROP / len, crop);
    const vfloat step = LSD_GRADIENT_SAMPLE_DIST / len;
    incx = incx * step;
    incy = incy * step;
    pfx = pfx - incx;
    pfy = pfy - incy;
    pcx = pcx + incx;
    pcy = pcy + incy;
    const vint short_segment = len < LSD_MIN_EPL_LENGTH_CROP;
    const vfloat pad = (LSD_MIN_EPL_LENGTH_CROP - len) / 2.0f;
    pfx = VSEL(pfx, pfx - incx * pad, short_segment);
    pfy = VSEL(pfy, pfy - incy * pad, short_segment);
    pcx = VSEL(pcx, pcx + incx * pad, short_segment);
    pcy = VSEL(pcy, pcy + incy * pad, short_segment);

    /* 8. both ends inside the sampling box; the near end slides back onto it */
    const float lo = (float)LSD_SAMPLE_POINT_TO_BORDER;
    const float hx = (float)(u.width - LSD_SAMPLE_POINT_TO_BORDER);
    const float hy = (float)(u.height - LSD_SAMPLE_POINT_TO_BORDER);
    map_epl_fail(&code, &pending, map_epl_outside(pfx, pfy, lo, hx, hy), MAP_CODE_OOB);
    const vint close_out = map_epl_outside(pcx, pcy, lo, hx, hy);
    const vint xlo = pcx <= lo;
    const vint xs = xlo | (pcx >= hx);
    const vfloat tx = (VSEL((vfloat)hx, (vfloat)lo, xlo) - pcx) / incx; /* one division */
    pcx = VSEL(pcx, pcx + tx * incx, xs); /* tx, xs come from the old pcx */
    pcy = VSEL(pcy, pcy + tx * incy, xs);
    const vint ylo = pcy <= lo;
    const vint ys = ylo | (pcy >= hy);
    const vfloat ty = (VSEL((vfloat)hy, (vfloat)lo, ylo) - pcy) / incy;
    pcx = VSEL(pcx, pcx + ty * incx, ys); /* ty, ys come from the old pcy */
    pcy = VSEL(pcy, pcy + ty * incy, ys);
    const vfloat fx = pcx - pfx;
    const vfloat fy = pcy - pfy;
    const vfloat new_len = sqrt(fx * fx + fy * fy);
    map_epl_fail(&code, &pending,
                 close_out & (map_epl_outside(pcx, pcy, lo, hx, hy) |
                              (new_len < LSD_MIN_EPL_LENGTH_CLIPPED)),
                 MAP_CODE_OOB);

    if (!VANY(pending)) {
        map_epl_no_scan(c, code, e, jobs);
        return;
    }

    /* 9. scan length: step i >= 1 runs while every earlier one ran and i has not passed pClose.
     * pFar + (float)i * inc is monotone in i (float products and sums round monotonically), so a
     * step's test holds for i = 1 .. k and fails after: k is found by bisection over 0 .. 41
     * (6 rounds) instead of testing the steps one by one (the same n). */
    const vint neg_x = incx < 0.0f;
    const vint neg_y = incy < 0.0f;
    vint k_lo = (vint)0; /* steps 1 .. k_lo run */
    vint k_hi = (vint)(MAP_MAX_STEPS + 1);
    for (int it = 0; it < 6; ++it) {
        const vint mid = (k_lo + k_hi + 1) >> 1;
        const vfloat fi = VCONVERT(float, mid);
        const vfloat cx = pfx + fi * incx;
        const vfloat cy = pfy + fi * incy;
        const vint runs = (neg_x == (cx > pcx)) & (neg_y == (cy > pcy));
        k_lo = VSEL(k_lo, mid, runs);
        k_hi = VSEL(mid - 1, k_hi, runs);
    }
    const vint n = k_lo + 1;
    map_epl_fail(&code, &pending, n > MAP_MAX_STEPS, MAP_CODE_ARITH);

    /* 5. the five keyframe samples K_-2 .. K_+2 at (x, y) + k lambda e (gathered per lane,
     * interpolated per block), only for the lanes that passed every check: they decide nothing
     * above, so sampling them last skips the gathers of blocks whose lanes all failed.
     * 10. squared keyframe gradient along the line (sample distance lambda) */
    const vfloat zero = (vfloat)0.0f;
    vfloat km2 = zero, km1 = zero, k0 = zero, kp1 = zero, kp2 = zero, grad = zero;
    if (VANY(pending)) {
        const vfloat ex1 = epx * lambda;
        const vfloat ey1 = epy * lambda;
        const vint sampled = pending != 0;
        km2 = map_interp_cache_v(kf_cache, u.width, first_x, first_y, sampled);
        km1 = map_interp_cache_v(kf_cache, u.width, xf - ex1, yf - ey1, sampled);
        k0 = map_interp_cache_v(kf_cache, u.width, xf, yf, sampled);
        kp1 = map_interp_cache_v(kf_cache, u.width, xf + ex1, yf + ey1, sampled);
        kp2 = map_interp_cache_v(kf_cache, u.width, last_x, last_y, sampled);
        vfloat t = kp2 - kp1;
        grad = t * t;
        t = kp1 - k0;
        grad = grad + t * t;
        t = k0 - km1;
        grad = grad + t * t;
        t = km1 - km2;
        grad = grad + t * t;
        grad = grad / (lambda * lambda);
    }

    /* 11. outputs */
    const vint scan = pending;
    map_epl_pass(c, code, e);
    e->epx = VSEL(zero, epx, scan);
    e->epy = VSEL(zero, epy, scan);
    e->lambda = VSEL(zero, lambda, scan);
    e->epl_length = VSEL(zero, len, scan);
    e->sx = VSEL(zero, incx, scan);
    e->sy = VSEL(zero, incy, scan);
    e->grad_along = VSEL(zero, grad, scan);

    VSTORE(VSEL((vint)0, n, scan), jobs->n);
    if (!VANY(scan)) return; /* no lane scans: only the lengths matter */
    /* the samples in the reference frame's brightness (u.aff_a, u.aff_b: 1, 0 leaves them) */
    VSTORE(u.aff_a * km2 + u.aff_b, jobs->k[0]);
    VSTORE(u.aff_a * km1 + u.aff_b, jobs->k[1]);
    VSTORE(u.aff_a * k0 + u.aff_b, jobs->k[2]);
    VSTORE(u.aff_a * kp1 + u.aff_b, jobs->k[3]);
    VSTORE(u.aff_a * kp2 + u.aff_b, jobs->k[4]);
    VSTORE(pfx, jobs->px);
    VSTORE(pfy, jobs->py);
    VSTORE(incx, jobs->sx);
    VSTORE(incy, jobs->sy);
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_epipolar(const map_update u, __global const int *restrict bands,
                               __global const map_cache_t *restrict kf_cache
                               CH_IN(ch_check_to_epipolar, map_checked)
                               CH_OUT(ch_epipolar_to_generate, map_job)
                               CH_OUT(ch_epipolar_to_depth, map_epl))
{
    CH_OPEN(ch_check_to_epipolar);
    CH_OPEN(ch_epipolar_to_generate);
    CH_OPEN(ch_epipolar_to_depth);
    int r0, r1;
    map_rows(bands, 1, u.height, &r0, &r1);
    const int nbx = u.width / MAP_UNROLL;
    for (int r = r0; r < r1; ++r) {
        PIPELINE_LOOP
        for (int bx = 0; bx < nbx; ++bx) {
            map_checked c;
            map_epl e;
            map_job_lanes jobs;
            CH_READ(ch_check_to_epipolar, c);
            map_epipolar_block(c, r, bx, u, kf_cache, &e, &jobs);
            VLANE_LOOP(l) {
                if (jobs.n[l] > 0) {
                    const map_job job = map_job_of(&jobs, l);
                    CH_WRITE(ch_epipolar_to_generate, job);
                }
            }
            CH_WRITE(ch_epipolar_to_depth, e);
        }
    }
    map_job end = map_epipolar_end_job();
    CH_WRITE(ch_epipolar_to_generate, end);
    CH_CLOSE_READ(ch_check_to_epipolar);
    CH_CLOSE_WRITE(ch_epipolar_to_generate);
    CH_CLOSE_WRITE(ch_epipolar_to_depth);
}
#endif
