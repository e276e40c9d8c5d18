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

/* Regularisation [1.6] */
#define LSD_REG_DIST_VAR 0.005625f

#endif /* LSD_COMMON_CONSTANTS_H */
