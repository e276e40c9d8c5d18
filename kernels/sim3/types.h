/* kernels/sim3/types.h -- the elements that flow through the Sim(3) alignment channels.
 *
 * Like the tracking core (kernels/tracking/types.h, whose track_point, track_uv, track_warped
 * and track_sample this pipeline reuses unchanged), every element is a BLOCK of SIM3_UNROLL
 * keypoints, one per vector lane. Mirrored in host/sim3/types.py (a test checks the sizes).
 */
#ifndef LSD_SIM3_TYPES_H
#define LSD_SIM3_TYPES_H

#include "sim3/params.h"
#include "tracking/types.h"

/* Kernel argument: Q, the 2x2 in-plane (roll) block of the relative rotation (facts 5), which
 * turns the reference keyframe's gradient into the target frame for the ESM gradient. */
typedef struct {
    float q00, q01, q10, q11;
} sim3_roll;

/* ch_read_to_residual: reference keyframe intensity, inverse-depth variance and inverse depth,
 * and the keyframe's half-central-difference gradient at the keypoint's pixel (for ESM). */
typedef struct {
    vfloat intensity, var, idepth, gx, gy;
} sim3_attr;

/* ch_depth_to_residual: the target keyframe's inverse depth and variance at the rounded
 * projected pixel; valid = in bounds and var > 0 (the target has a depth there). */
typedef struct {
    vfloat idepth, var;
    vint valid;
} sim3_target;

/* ch_residual_to_accumulate: the point in the target camera frame (x = y = 0, z = 1 when out of
 * bounds), the focal-scaled ESM gradient, the photometric residual rp with its final weight wp,
 * the depth residual rd with its final weight wd (both 0 without a target depth), the usage term,
 * and flags: bit 0 in bounds, bit 1 good, bit 2 has a depth residual. */
typedef struct {
    vfloat x, y, z, gx, gy, rp, wp, rd, wd, usage;
    vint flags;
} sim3_term;

#define SIM3_FLAG_IN_BOUNDS 1
#define SIM3_FLAG_GOOD 2
#define SIM3_FLAG_DEPTH 4

#endif /* LSD_SIM3_TYPES_H */
