/* kernels/tracking/params.h -- the compile-time parameters of the tracking pipeline.
 *
 * Documented defaults and allowed values; host/tracking/params.py holds the same table (a test
 * checks that they agree) and passes the values as -D options. A bad value stops the build.
 *
 * | define            | default | allowed          | meaning                                         |
 * |-------------------|---------|------------------|-------------------------------------------------|
 * | TRACK_BANKS       | 16      | 1, 2, 4, ..., 64 | partial-sum banks per accumulated quantity      |
 * | TRACK_UNROLL      | 16      | 1, 2, 4, 8, 16   | keypoints per loop iteration (vector lanes)     |
 * | TRACK_FIXED_POINT | 1       | 0, 1             | frame cache in Q8.8 fixed point (1) or float (0)|
 * | TRACK_CU          | 2       | 1 .. 8           | parallel pipelines, each a keypoint partition   |
 * | TRACK_GATHER      | 0       | 0, 1             | how the 4x4 windows are read: a lane loop into  |
 * |                   |         |                  | private arrays (0), or per-lane pixel loads     |
 * |                   |         |                  | built into vectors (1; e.g. AMD Zen 3)          |
 *
 * TRACK_UNROLL keypoints move through every stage per loop iteration, as the lanes of OpenCL
 * vector types (kernels/common/vector.h); channel elements are blocks of TRACK_UNROLL keypoints.
 * TRACK_BANKS must be a multiple of TRACK_UNROLL: each lane owns TRACK_BANKS / TRACK_UNROLL
 * partial sums and rotates through them from one iteration to the next, so every bank has a
 * static owner in hardware.
 */
#ifndef LSD_TRACKING_PARAMS_H
#define LSD_TRACKING_PARAMS_H

#ifndef TRACK_BANKS
#define TRACK_BANKS 16
#endif
#ifndef TRACK_UNROLL
#define TRACK_UNROLL 16
#endif
#ifndef TRACK_FIXED_POINT
#define TRACK_FIXED_POINT 1
#endif
#ifndef TRACK_CU
#define TRACK_CU 2
#endif
#ifndef TRACK_GATHER
#define TRACK_GATHER 0
#endif

#if TRACK_BANKS != 1 && TRACK_BANKS != 2 && TRACK_BANKS != 4 && TRACK_BANKS != 8 && \
    TRACK_BANKS != 16 && TRACK_BANKS != 32 && TRACK_BANKS != 64
#error "TRACK_BANKS must be 1, 2, 4, 8, 16, 32 or 64"
#endif
#if TRACK_UNROLL != 1 && TRACK_UNROLL != 2 && TRACK_UNROLL != 4 && TRACK_UNROLL != 8 && TRACK_UNROLL != 16
#error "TRACK_UNROLL must be 1, 2, 4, 8 or 16"
#endif
#if TRACK_BANKS % TRACK_UNROLL != 0
#error "TRACK_BANKS must be a multiple of TRACK_UNROLL"
#endif
#if TRACK_FIXED_POINT != 0 && TRACK_FIXED_POINT != 1
#error "TRACK_FIXED_POINT must be 0 or 1"
#endif
#if TRACK_CU < 1 || TRACK_CU > 8
#error "TRACK_CU must be in 1..8"
#endif
#if TRACK_GATHER != 0 && TRACK_GATHER != 1
#error "TRACK_GATHER must be 0 or 1"
#endif

/* The channel layer replicates channels per compute unit. */
#ifdef LSD_CU
#if LSD_CU != TRACK_CU
#error "LSD_CU and TRACK_CU disagree"
#endif
#else
#define LSD_CU TRACK_CU
#endif

/* Lanes per iteration for common/vector.h, and the banks each lane rotates through. */
#define LSD_VEC TRACK_UNROLL
#define TRACK_LANE_BANKS (TRACK_BANKS / TRACK_UNROLL)

/* Number of accumulated sums per bank: 21 (A, upper triangle) + 6 (g = sum w r J) + error +
 * usage + in-bounds count + good count + bad count + the 5 sums of the affine brightness fit
 * (w, w K, w K^2, w F, w K F) = 37. */
#define TRACK_NSUM 37

#endif /* LSD_TRACKING_PARAMS_H */
