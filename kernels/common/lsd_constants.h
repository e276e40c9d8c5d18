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

#endif /* LSD_COMMON_CONSTANTS_H */
