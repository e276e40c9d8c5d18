/* kernels/mapping/types.h -- memory records and channel elements of the mapping pipeline.
 *
 * Mirrored in host/mapping/types.py (a test checks the sizes). Slow-part elements are BLOCKS of
 * MAP_UNROLL consecutive pixels of one row (structure of vectors, kernels/common/vector.h);
 * fast-part elements are groups of MAP_FAST_UNROLL scan samples; jobs and matches are scalars,
 * one per scanned keypoint. Flags that travel are 0/1 ints.
 */
#ifndef LSD_MAPPING_TYPES_H
#define LSD_MAPPING_TYPES_H

#include "mapping/params.h"
#include "common/types.h"
#include "common/vector.h"

/* --- memory ------------------------------------------------------------------------------ */

/* One keyframe pixel, the thesis's 192-bit record (3 x 64-bit words): valid, blacklisted,
 * validity score, op-code, the reserved word (here: nextStereoFrameMinID), inverse depth and its
 * variance, smoothed inverse depth and its variance. opcode: this update's outcome (MAP_OP_*). */
typedef struct {
    uchar valid;
    char blacklisted;
    uchar validity;
    uchar opcode;
    float next_stereo;
    float idepth, var, sidepth, svar;
} map_record;

/* Per-update scalars (one kernel argument for every stage). Geometry in float32, computed once
 * on the host: "kf_to_ref" is the reference frame's pose relative to the keyframe inverted, i.e.
 * a keyframe point p maps to r_kf_to_ref p + t_kf_to_ref in the reference camera. */
typedef struct {
    float fx, fy, cx, cy;          /* level-0 intrinsics */
    float fxi, fyi, cxi, cyi;      /* K^-1: 1/fx, 1/fy, -cx/fx, -cy/fy */
    float r00, r01, r02, r10, r11, r12, r20, r21, r22; /* R_kf_to_ref, row-major */
    float t0, t1, t2;              /* t_kf_to_ref */
    float kr00, kr01, kr02, kr10, kr11, kr12, kr20, kr21, kr22; /* K R_kf_to_ref */
    float kt0, kt1, kt2;           /* K t_kf_to_ref */
    float c0, c1, c2;              /* t_ref_to_kf: the reference camera centre in the keyframe */
    float tracking_residual;       /* the reference frame's initialTrackedResidual */
    float ref_id;                  /* the reference frame's id */
    float frames_tracked;          /* keyframe numFramesTrackedOnThis */
    float frames_mapped;           /* keyframe numMappedOnThis */
    float aff_a, aff_b;            /* the reference frame's brightness against the keyframe,
                                    * I_ref ~ aff_a I_kf + aff_b (tracking's affine model;
                                    * 1, 0 without it): the stereo match maps K through it */
    int width, height;
    int observe;                   /* 1: stereo observation; 0: pass through to the filters */
    int fill;                      /* 1: fill holes */
    int regularize;                /* 1: regularise */
    int remove_occlusions;         /* 1: regularise with occlusion removal */
    int use_tracking_flags;        /* 1: the reference frame was tracked on this keyframe */
    int reactivated;               /* 1: the keyframe is a re-activated one (never skip as good) */
} map_update;

/* --- slow part (blocks of MAP_UNROLL pixels) ---------------------------------------------- */

/* the hypothesis of each lane: map_record unpacked */
typedef struct {
    vint valid, blacklisted, validity, opcode;
    vfloat next_stereo, idepth, var, sidepth, svar;
} map_hyp;

/* ch_unpack_to_check */
typedef struct {
    map_hyp h;
    vfloat intensity; /* keyframe image at the pixel */
} map_unpacked;

/* ch_check_to_epipolar: maxGrad (3x3 max of |grad| with half differences), raw central
 * differences of the keyframe image, and the dispatch decision (MAP_ACT_*). */
typedef struct {
    map_hyp h;
    vfloat maxgrad, gx, gy;
    vint action;
} map_checked;

/* ch_epipolar_to_depth: what the depth calculation needs besides the match. code is
 * MAP_CODE_SCAN when a job went to the fast part, else the final stereo code. */
typedef struct {
    map_hyp h;
    vfloat maxgrad, gx, gy;
    vint action, code;
    vfloat epx, epy;        /* normalised epipolar direction in the keyframe */
    vfloat lambda;          /* rescale factor: depth in ref / depth in keyframe */
    vfloat epl_length;      /* uncropped epipolar length L */
    vfloat sx, sy;          /* one step along the line in the reference frame */
    vfloat grad_along;      /* G: squared keyframe gradient along the line */
} map_epl;

/* ch_depth_to_integrate */
typedef struct {
    map_hyp h;
    vfloat maxgrad;
    vint action, code;      /* code: 0 success, -1..-4 LSD-SLAM codes, MAP_CODE_EPL, MAP_CODE_NONE */
    vfloat rho, var_obs, epl_length;
    vint steps;             /* scan steps (0 when no scan) */
} map_obs;

/* ch_integrate_to_fill, ch_fill_to_regularize, ch_regularize_to_pack */
typedef struct {
    map_hyp h;
    vfloat maxgrad;
    vint steps;
} map_px;

/* --- fast part ------------------------------------------------------------------------------ */

typedef VTYPEN(float, MAP_FU) fvfloat;
typedef VTYPEN(int, MAP_FU) fvint;

/* ch_epipolar_to_generate and ch_generate_to_lpu: one scan. Sample j (0 <= j < n + 4) lies at
 * (px, py) + (j - 2) (sx, sy); the SSD of step i (0 <= i < n) uses samples i .. i + 4 against the
 * keyframe samples k[0..4] = K_-2 .. K_2. n == 0 marks the end of the stream. */
typedef struct {
    float px, py, sx, sy;
    float k[5];
    int n;
} map_job;

/* ch_generate_to_fetch: sample positions; valid 1 for a sample, 0 for a padding lane; a group
 * whose valid lanes are all -1 marks the end of the stream. */
typedef struct {
    fvfloat x, y;
    fvint valid;
} map_points;

/* ch_fetch_to_subpixel: the 2x2 window of each sample and its fractional position (float
 * pixels), or in fixed point the Q8.8 pixels and the Q0.8 weights. */
#if MAP_FIXED_POINT
typedef fvint map_wpix;
typedef fvint map_wfrac;
#else
typedef fvfloat map_wpix;
typedef fvfloat map_wfrac;
#endif
typedef struct {
    map_wpix p00, p01, p10, p11;
    map_wfrac fx, fy;
    fvint valid;
} map_window;

/* ch_subpixel_to_lpu */
typedef struct {
    fvfloat value;
    fvint valid;
} map_samples;

/* ch_lpu_to_depth: the outcome of one scan. err_pre / err_post are -1 (and diff_* -1) when the
 * best sample is the first / last; i_second is -1 when there is no second. */
typedef struct {
    float err_best, err_second, err_pre, err_post, diff_pre, diff_post;
    float bx, by;
    int i_best, i_second, n, pad;
} map_match;

#endif /* LSD_MAPPING_TYPES_H */
