/* kernels/sim3/params.h -- the compile-time parameters of the Sim(3) alignment pipeline.
 *
 * Documented defaults and allowed values; host/sim3/params.py holds the same table (a test
 * checks that they agree) and passes the values as -D options. A bad value stops the build.
 *
 * | define            | default | allowed          | meaning                                         |
 * |-------------------|---------|------------------|-------------------------------------------------|
 * | SIM3_BANKS        | 16      | 1, 2, 4, ..., 64 | partial-sum banks per accumulated quantity      |
 * | SIM3_UNROLL       | 16      | 1, 2, 4, 8, 16   | keypoints per loop iteration (vector lanes)     |
 * | SIM3_FIXED_POINT  | 1       | 0, 1             | frame cache in Q8.8 fixed point (1) or float (0)|
 * | SIM3_CU           | 2       | 1 .. 8           | parallel pipelines, each a keypoint partition   |
 * | SIM3_GATHER       | 0       | 0, 1             | how the 4x4 frame windows and the target depths |
 * |                   |         |                  | are read: lane loops (0) or per-lane loads      |
 * |                   |         |                  | built into vectors (1)                          |
 *
 * The pipeline reuses the tracking core's keypoint read, projection and frame-cache
 * interpolation bodies (kernels/tracking/read.h, project.h, interp.h). Those are written against
 * the TRACK_* names, so this header defines TRACK_UNROLL, TRACK_FIXED_POINT, TRACK_GATHER,
 * TRACK_BANKS and TRACK_CU from the SIM3_* values before it includes kernels/tracking/params.h:
 * one Sim(3) program is one instance of those bodies with its own parameters. Define the SIM3_*
 * names only; a TRACK_* define on the command line of a Sim(3) build is an error.
 */
#ifndef LSD_SIM3_PARAMS_H
#define LSD_SIM3_PARAMS_H

#ifndef SIM3_BANKS
#define SIM3_BANKS 16
#endif
#ifndef SIM3_UNROLL
#define SIM3_UNROLL 16
#endif
#ifndef SIM3_FIXED_POINT
#define SIM3_FIXED_POINT 1
#endif
#ifndef SIM3_CU
#define SIM3_CU 2
#endif
#ifndef SIM3_GATHER
#define SIM3_GATHER 0
#endif

#if SIM3_BANKS != 1 && SIM3_BANKS != 2 && SIM3_BANKS != 4 && SIM3_BANKS != 8 && \
    SIM3_BANKS != 16 && SIM3_BANKS != 32 && SIM3_BANKS != 64
#error "SIM3_BANKS must be 1, 2, 4, 8, 16, 32 or 64"
#endif
#if SIM3_UNROLL != 1 && SIM3_UNROLL != 2 && SIM3_UNROLL != 4 && SIM3_UNROLL != 8 && SIM3_UNROLL != 16
#error "SIM3_UNROLL must be 1, 2, 4, 8 or 16"
#endif
#if SIM3_BANKS % SIM3_UNROLL != 0
#error "SIM3_BANKS must be a multiple of SIM3_UNROLL"
#endif
#if SIM3_FIXED_POINT != 0 && SIM3_FIXED_POINT != 1
#error "SIM3_FIXED_POINT must be 0 or 1"
#endif
#if SIM3_CU < 1 || SIM3_CU > 8
#error "SIM3_CU must be in 1..8"
#endif
#if SIM3_GATHER != 0 && SIM3_GATHER != 1
#error "SIM3_GATHER must be 0 or 1"
#endif

#if defined(TRACK_UNROLL) || defined(TRACK_BANKS) || defined(TRACK_CU) || \
    defined(TRACK_FIXED_POINT) || defined(TRACK_GATHER)
#error "a Sim(3) program takes SIM3_* parameters only (the TRACK_* ones are derived from them)"
#endif
#define TRACK_UNROLL SIM3_UNROLL
#define TRACK_BANKS SIM3_BANKS
#define TRACK_CU SIM3_CU
#define TRACK_FIXED_POINT SIM3_FIXED_POINT
#define TRACK_GATHER SIM3_GATHER
#include "tracking/params.h"

#define SIM3_LANE_BANKS (SIM3_BANKS / SIM3_UNROLL)

/* Number of accumulated sums per bank: 28 (A, 7x7 upper triangle) + 7 (g = sum W r J) +
 * photometric error + depth error + usage + photometric count + depth count + good + bad = 42. */
#define SIM3_NSUM 42

#endif /* LSD_SIM3_PARAMS_H */
