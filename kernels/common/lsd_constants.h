/* kernels/common/lsd_constants.h -- constants of the original LSD-SLAM used inside kernels.
 *
 * Values as listed in shared/reference/lsd-slam-facts.md (section in brackets). The host mirrors
 * them in host/constants.py; tests/test_constants.py checks that the two agree.
 */
#ifndef LSD_COMMON_CONSTANTS_H
#define LSD_COMMON_CONSTANTS_H

/* Tracking [1.2, 1.3, 4.3, 4.4] */
#define LSD_MAX_DIFF_CONSTANT 1600.0f      /* 40^2: constant part of the per-point good test */
#define LSD_MAX_DIFF_GRAD_MULT 0.25f       /* 0.5^2: gradient part of the good test */
#define LSD_CAMERA_PIXEL_NOISE2 16.0f      /* cameraPixelNoise^2 (sigma_I^2) */
#define LSD_VAR_WEIGHT 1.0f                /* multiplies the reference depth variance */
#define LSD_HUBER_D_SE3 1.5f               /* huber_d / 2 for SE3 tracking */

/* Depth hypotheses [1.4] */
#define LSD_VALIDITY_COUNTER_MAX 5.0f
#define LSD_VALIDITY_COUNTER_MAX_VARIABLE 250.0f
#define LSD_VALIDITY_COUNTER_INC 5
#define LSD_VALIDITY_COUNTER_DEC 5
#define LSD_VALIDITY_COUNTER_INITIAL_OBSERVE 5
#define LSD_VAL_SUM_MIN_FOR_CREATE 30
#define LSD_VAL_SUM_MIN_FOR_KEEP 24
#define LSD_VAL_SUM_MIN_FOR_UNBLACKLIST 100
#define LSD_MIN_BLACKLIST (-1)
#define LSD_SUCC_VAR_INC_FAC 1.01f
#define LSD_FAIL_VAR_INC_FAC 1.1f
#define LSD_MAX_VAR 0.25f
#define LSD_VAR_RANDOM_INIT_INITIAL 0.125f
#define LSD_VAR_GT_INIT_INITIAL 0.0001f

/* Stereo [1.5] */
#define LSD_MIN_DEPTH 0.05f
#define LSD_MAX_EPL_LENGTH_CROP 30.0f
#define LSD_MIN_EPL_LENGTH_CROP 3.0f
#define LSD_GRADIENT_SAMPLE_DIST 1.0f
#define LSD_SAMPLE_POINT_TO_BORDER 7
#define LSD_MAX_ERROR_STEREO 1300.0f
#define LSD_MIN_DISTANCE_ERROR_STEREO 1.5f
#define LSD_STEREO_EPL_VAR_FAC 2.0f
#define LSD_MIN_EPL_GRAD_SQUARED 4.0f
#define LSD_MIN_EPL_LENGTH_SQUARED 1.0f
#define LSD_MIN_EPL_ANGLE_SQUARED 0.09f
#define LSD_MIN_USE_GRAD 5.0f
#define LSD_DIVISION_EPS 1e-10f

/* Line stereo and its variance [7.5, 7.6] */
#define LSD_MAX_IDEPTH_SEARCH 20.0f        /* 1/MIN_DEPTH: top of the searched interval */
#define LSD_MIN_EPL_LAMBDA 0.7f            /* scale change lambda must lie in (0.7, 1.4) */
#define LSD_MAX_EPL_LAMBDA 1.4f
#define LSD_MIN_EPL_POINT_DEPTH 0.001f     /* near/far end must be in front of the ref camera */
#define LSD_MIN_EPL_LENGTH_CLIPPED 8.0f    /* segment length after sliding onto the border */
#define LSD_MAX_ERROR_STEREO_PRE_FAC 4.0f  /* not found before sub-pixel: E > 4 * 1300 */
#define LSD_MAX_ERROR_STEREO_GRAD_FAC 20.0f /* not found after: E > 1300 + 20 * sqrt(G) */
#define LSD_PHOTO_DISPARITY_FAC 4.0f       /* sigma2_photo = 4 * sigma_I^2 / G */
#define LSD_GEO_DISPARITY_TAU_FAC 0.25f    /* tau = 0.25 * (1 + tracking residual) */
#define LSD_DISCRETIZATION_VAR 0.5f        /* discretisation term without sub-pixel */
#define LSD_DISCRETIZATION_VAR_SUBPIXEL 0.05f

/* Update result handling: validity cap and stereo skip [7.8] */
#define LSD_VALIDITY_COUNTER_GRAD_NORM 255.0f /* cap 5 + maxGrad * 250 / 255 */
#define LSD_SKIP_INC_MIN 3.0f              /* inc = max(3, tracked / (mapped + 5)) */
#define LSD_SKIP_MAPPED_OFFSET 5.0f
#define LSD_SKIP_PARITY_SCALE 10000.0f     /* + floor(L * 10000) mod 2 */
#define LSD_SKIP_SHORT_EPL_LENGTH 1.5f     /* if L < 1.5: inc *= 3 */
#define LSD_SKIP_SHORT_EPL_FAC 3.0f

/* Propagation to a new keyframe [8.3] */
#define LSD_PROPAGATE_BORDER_LO 2.1f       /* keep if 2.1 < u' < w - 3.1 (and v' likewise) */
#define LSD_PROPAGATE_BORDER_HI 3.1f

/* Regularisation [1.6] */
#define LSD_REG_DIST_VAR 0.005625f

#endif /* LSD_COMMON_CONSTANTS_H */
