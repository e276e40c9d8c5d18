/* kernels/mapping/depth.cl -- mapping stage (depth 1): new depth from the match, sub-pixel stereo.
 *
 * LSD-SLAM's doLineStereo after the scan (facts 7.5 steps 7-12, 7.6), per lane whose code is
 * MAP_CODE_SCAN, with E = err_best, in this order (float32, this operation order):
 *  1. E > 4 * 1300                                                    -> MAP_CODE_NOT_FOUND
 *  2. |i_best - i_second| > 1 && 1.5f * E > err_second                -> MAP_CODE_FAILED
 *  3. sub-pixel: gpp = -(err_pre - diff_pre), gpt = +(E - diff_pre), gqt = -(E - diff_post),
 *     gqq = +(err_post - diff_post); "differ" is (a < 0) != (b < 0). None if err_pre < 0 or
 *     err_post < 0 (best at an end; LSD's debug-build test, kept deliberately); else none if gqt
 *     and gpt differ; else if gpp and gpt differ: none if also gqq and gqt differ (two
 *     crossings), else PRE; else if gqq and gqt differ: POST; else none.
 *       PRE:  d = gpt / (gpt - gpp); bx -= d * sx; by -= d * sy;
 *             E = (E - (2 * d) * gpt) - ((gpp - gpt) * d) * d
 *       POST: d = gqt / (gqt - gqq); bx += d * sx; by += d * sy;
 *             E = (E + (2 * d) * gqt) + ((gqq - gqt) * d) * d
 *  4. E > 1300 + sqrt(grad_along) * 20                                -> MAP_CODE_NOT_FOUND
 *  5. q = (fxi x + cxi, fyi y + cyi, 1). sx^2 > sy^2 (mostly horizontal line):
 *       oldX = fxi bx + cxi; nom = oldX t2 - t0; dot0 = (q0 r00 + q1 r01) + r02;
 *       dot2 = (q0 r20 + q1 r21) + r22; rho = (dot0 - oldX dot2) / nom;
 *       alpha = ((sx fxi) (dot0 t2 - dot2 t0)) / (nom nom)
 *     else the same with y, fyi, row 1 of R and t1. Negative rho is allowed (no -2).
 *  6. photo = (4 * 16) / (grad_along + 1e-10); tau = 0.25 (1 + tracking_residual);
 *     gix = 0.5 gx, giy = 0.5 gy; geo = (gix epx + giy epy) + 1e-10;
 *     geo = ((tau tau) (gix gix + giy giy)) / (geo geo);
 *     var_obs = (alpha alpha) (((c lambda) lambda + geo) + photo), c = 0.05 after PRE/POST else 0.5
 *  7. MAP_CODE_OK with rho, var_obs.
 * Output lanes: h, maxgrad, action and epl_length from the block; code as above for scan lanes,
 * the block's code otherwise; rho and var_obs only for MAP_CODE_OK lanes (else 0); steps = the
 * match's n for every scan lane (the scan ran, whatever its outcome), 0 otherwise.
 *
 * Channels  : ch_epipolar_to_depth  (map_epl)   in,  every block of the band's rows at depth 1,
 *                                                   row-major
 *             ch_lpu_to_depth       (map_match) in,  one match per MAP_CODE_SCAN lane, consumed in
 *                                                   lane order (block by block, lane 0 first)
 *             ch_depth_to_integrate (map_obs)   out, one block per input block
 * Arguments : u (map_update), bands (2 ints per compute unit)
 * Parameters: MAP_UNROLL, MAP_CU
 *
 * Function for a fused kernel: map_depth_block(epl block, matches[MAP_UNROLL], x0, y, u, &obs)
 * (matches[l] is read only where lane l is a scan lane).
 */
#include "mapping/channels.h"
#include "mapping/common.h"

/* The observation of one block of pixels (x0 + l, y). m[l] is the match of lane l if its code is
 * MAP_CODE_SCAN, and is ignored otherwise. */
static inline void map_depth_block(const map_epl e, const map_match *m, const int x0, const int y,
                                   const map_update u, map_obs *o)
{
    if (!VANY(e.code == MAP_CODE_SCAN)) { /* no scanned lane: the codes pass, values are zero */
        o->h = e.h;
        o->maxgrad = e.maxgrad;
        o->action = e.action;
        o->code = e.code;
        o->rho = (vfloat)0.0f;
        o->var_obs = (vfloat)0.0f;
        o->epl_length = e.epl_length;
        o->steps = (vint)0;
        return;
    }
    /* the matches as lanes: each field a vector literal of the lanes' values (no private array
     * filled lane by lane and reloaded whole, which fails store-to-load forwarding) */
#define MAP_DEPTH_FIELD(field, l) m[(l)].field
#define MAP_DEPTH_LANES(t, field) ((t)(VLANES_OF(LSD_VEC, MAP_DEPTH_FIELD, field, VIOTA)))
    const vint scan = e.code == MAP_CODE_SCAN;
    const vfloat err_second = MAP_DEPTH_LANES(vfloat, err_second);
    const vfloat err_pre = MAP_DEPTH_LANES(vfloat, err_pre);
    const vfloat err_post = MAP_DEPTH_LANES(vfloat, err_post);
    const vfloat diff_pre = MAP_DEPTH_LANES(vfloat, diff_pre);
    const vfloat diff_post = MAP_DEPTH_LANES(vfloat, diff_post);
    const vint di = MAP_DEPTH_LANES(vint, i_best) - MAP_DEPTH_LANES(vint, i_second);
    vfloat E = MAP_DEPTH_LANES(vfloat, err_best);
    vfloat bx = MAP_DEPTH_LANES(vfloat, bx);
    vfloat by = MAP_DEPTH_LANES(vfloat, by);

    /* 1, 2: the error too large, or an ambiguous non-adjacent second best */
    const vint not_found = E > LSD_MAX_ERROR_STEREO_PRE_FAC * LSD_MAX_ERROR_STEREO;
    const vint failed = ((di > 1) | (di < -1)) & (LSD_MIN_DISTANCE_ERROR_STEREO * E > err_second);

    /* 3: sub-pixel refinement */
    const vfloat gpp = -(err_pre - diff_pre);
    const vfloat gpt = +(E - diff_pre);
    const vfloat gqt = -(E - diff_post);
    const vfloat gqq = +(err_post - diff_post);
    const vint at_end = (err_pre < 0.0f) | (err_post < 0.0f);
    const vint slope = (gqt < 0.0f) ^ (gpt < 0.0f);
    const vint pre_cross = (gpp < 0.0f) ^ (gpt < 0.0f);
    const vint post_cross = (gqq < 0.0f) ^ (gqt < 0.0f);
    const vint refine = !(at_end | slope);
    const vint do_pre = refine & pre_cross & !post_cross;
    const vint do_post = refine & !pre_cross & post_cross;
    const vfloat d_pre = gpt / (gpt - gpp);
    const vfloat d_post = gqt / (gqt - gqq);
    const vfloat E_pre = (E - (2.0f * d_pre) * gpt) - ((gpp - gpt) * d_pre) * d_pre;
    const vfloat E_post = (E + (2.0f * d_post) * gqt) + ((gqq - gqt) * d_post) * d_post;
    bx = VSEL(VSEL(bx, bx + d_post * e.sx, do_post), bx - d_pre * e.sx, do_pre);
    by = VSEL(VSEL(by, by + d_post * e.sy, do_post), by - d_pre * e.sy, do_pre);
    E = VSEL(VSEL(E, E_post, do_post), E_pre, do_pre);
    const vint did_subpixel = do_pre | do_post;

    /* 4: the error against the gradient along the line */
    const vint not_found_after =
        E > LSD_MAX_ERROR_STEREO + sqrt(e.grad_along) * LSD_MAX_ERROR_STEREO_GRAD_FAC;

    /* 5: inverse depth, along the dominant axis of the line */
    const vfloat q0 = u.fxi * VCONVERT(float, map_lane_x(x0)) + u.cxi;
    const float q1 = u.fyi * (float)y + u.cyi;
    /* (q2 = 1: the last term of each dot product is the matrix entry itself) */
    const vfloat dot0 = (q0 * u.r00 + q1 * u.r01) + u.r02;
    const vfloat dot1 = (q0 * u.r10 + q1 * u.r11) + u.r12;
    const vfloat dot2 = (q0 * u.r20 + q1 * u.r21) + u.r22;
    const vfloat old_x = u.fxi * bx + u.cxi;
    const vfloat nom_x = old_x * u.t2 - u.t0;
    const vfloat rho_x = (dot0 - old_x * dot2) / nom_x;
    const vfloat alpha_x = ((e.sx * u.fxi) * (dot0 * u.t2 - dot2 * u.t0)) / (nom_x * nom_x);
    const vfloat old_y = u.fyi * by + u.cyi;
    const vfloat nom_y = old_y * u.t2 - u.t1;
    const vfloat rho_y = (dot1 - old_y * dot2) / nom_y;
    const vfloat alpha_y = ((e.sy * u.fyi) * (dot1 * u.t2 - dot2 * u.t1)) / (nom_y * nom_y);
    const vint horizontal = e.sx * e.sx > e.sy * e.sy;
    const vfloat rho = VSEL(rho_y, rho_x, horizontal);
    const vfloat alpha = VSEL(alpha_y, alpha_x, horizontal);

    /* 6: observation variance */
    const vfloat photo =
        (LSD_PHOTO_DISPARITY_FAC * LSD_CAMERA_PIXEL_NOISE2) / (e.grad_along + LSD_DIVISION_EPS);
    const float tau = LSD_GEO_DISPARITY_TAU_FAC * (1.0f + u.tracking_residual);
    const vfloat gix = 0.5f * e.gx;
    const vfloat giy = 0.5f * e.gy;
    vfloat geo = (gix * e.epx + giy * e.epy) + LSD_DIVISION_EPS;
    geo = ((tau * tau) * (gix * gix + giy * giy)) / (geo * geo);
    const vfloat disc = VSEL((vfloat)LSD_DISCRETIZATION_VAR, (vfloat)LSD_DISCRETIZATION_VAR_SUBPIXEL,
                             did_subpixel);
    const vfloat var_obs = (alpha * alpha) * (((disc * e.lambda) * e.lambda + geo) + photo);

    /* 7: the code, first failing test first */
    vint code = (vint)MAP_CODE_OK;
    code = VSEL(code, (vint)MAP_CODE_NOT_FOUND, not_found_after);
    code = VSEL(code, (vint)MAP_CODE_FAILED, failed);
    code = VSEL(code, (vint)MAP_CODE_NOT_FOUND, not_found);
    code = VSEL(e.code, code, scan);
    const vint ok = code == MAP_CODE_OK;
    o->h = e.h;
    o->maxgrad = e.maxgrad;
    o->action = e.action;
    o->code = code;
    o->rho = VSEL((vfloat)0.0f, rho, ok);
    o->var_obs = VSEL((vfloat)0.0f, var_obs, ok);
    o->epl_length = e.epl_length;
    o->steps = VSEL((vint)0, MAP_DEPTH_LANES(vint, n), scan);
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_depth(const map_update u, __global const int *restrict bands
                            CH_IN(ch_epipolar_to_depth, map_epl)
                            CH_IN(ch_lpu_to_depth, map_match)
                            CH_OUT(ch_depth_to_integrate, map_obs))
{
    int r0, r1;
    map_rows(bands, 1, u.height, &r0, &r1);
    const int n_blk = (r1 - r0) * (u.width / LSD_VEC);
    CH_OPEN(ch_epipolar_to_depth);
    CH_OPEN(ch_lpu_to_depth);
    CH_OPEN(ch_depth_to_integrate);
    map_match none;
    none.err_best = none.err_second = none.err_pre = none.err_post = 0.0f;
    none.diff_pre = none.diff_post = none.bx = none.by = 0.0f;
    none.i_best = none.i_second = none.n = none.pad = 0;
    int x0 = 0;
    int y = r0;
    PIPELINE_LOOP
    for (int b = 0; b < n_blk; ++b) {
        map_epl e;
        CH_READ(ch_epipolar_to_depth, e);
        int codes[LSD_VEC];
        VSTORE(e.code, codes);
        map_match m[LSD_VEC];
        VLANE_LOOP(l) {
            if (codes[l] == MAP_CODE_SCAN) CH_READ(ch_lpu_to_depth, m[l]);
            else m[l] = none;
        }
        map_obs o;
        map_depth_block(e, m, x0, y, u, &o);
        CH_WRITE(ch_depth_to_integrate, o);
        x0 += LSD_VEC;
        if (x0 == u.width) {
            x0 = 0;
            ++y;
        }
    }
    CH_CLOSE_READ(ch_epipolar_to_depth);
    CH_CLOSE_READ(ch_lpu_to_depth);
    CH_CLOSE_WRITE(ch_depth_to_integrate);
}
#endif
