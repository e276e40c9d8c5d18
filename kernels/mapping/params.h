/* kernels/mapping/params.h -- the compile-time parameters of the mapping pipeline.
 *
 * Documented defaults and allowed values; host/mapping/params.py holds the same table (a test
 * checks that they agree) and passes the values as -D options. A bad value stops the build.
 *
 * | define          | default | allowed            | meaning                                          |
 * |-----------------|---------|--------------------|--------------------------------------------------|
 * | MAP_UNROLL      | 8       | 1, 2, 4, 8, 16     | slow part: pixels per iteration (vector lanes)   |
 * | MAP_FAST_UNROLL | 8       | 1, 2, 4, 8, 16     | fast part: scan samples per iteration (lanes)    |
 * | MAP_FIXED_POINT | 0       | 0, 1               | keyframe / reference-frame caches in Q8.8 with   |
 * |                 |         |                    | fixed-point bilinear interpolation (1) or float  |
 * | MAP_CU          | 2       | 1 .. 8             | parallel pipelines, each a band of image rows    |
 * | MAP_MAX_WIDTH   | 640     | 64 .. 2048, /16    | row-buffer length: the widest image supported    |
 * | MAP_GATHER      | 0       | 0, 1               | how the lanes' 2x2 windows are read: a lane loop |
 * |                 |         |                    | the compiler may turn into hardware gathers (0), |
 * |                 |         |                    | or per-lane loads built into vectors (1; for     |
 * |                 |         |                    | targets with slow gathers, e.g. AMD Zen 3)       |
 *
 * The slow part (unpack .. epipolar, depth .. pack) moves MAP_UNROLL consecutive pixels of a row
 * per iteration; the image width must be a multiple of MAP_UNROLL (the host checks). The fast part
 * (generate, fetch, subpixel, lpu) moves MAP_FAST_UNROLL scan samples per iteration.
 */
#ifndef LSD_MAPPING_PARAMS_H
#define LSD_MAPPING_PARAMS_H

#ifndef MAP_UNROLL
#define MAP_UNROLL 8
#endif
#ifndef MAP_FAST_UNROLL
#define MAP_FAST_UNROLL 8
#endif
#ifndef MAP_FIXED_POINT
#define MAP_FIXED_POINT 0
#endif
#ifndef MAP_CU
#define MAP_CU 2
#endif
#ifndef MAP_MAX_WIDTH
#define MAP_MAX_WIDTH 640
#endif
#ifndef MAP_GATHER
#define MAP_GATHER 0
#endif

#if MAP_UNROLL != 1 && MAP_UNROLL != 2 && MAP_UNROLL != 4 && MAP_UNROLL != 8 && MAP_UNROLL != 16
#error "MAP_UNROLL must be 1, 2, 4, 8 or 16"
#endif
#if MAP_FAST_UNROLL != 1 && MAP_FAST_UNROLL != 2 && MAP_FAST_UNROLL != 4 && \
    MAP_FAST_UNROLL != 8 && MAP_FAST_UNROLL != 16
#error "MAP_FAST_UNROLL must be 1, 2, 4, 8 or 16"
#endif
#if MAP_FIXED_POINT != 0 && MAP_FIXED_POINT != 1
#error "MAP_FIXED_POINT must be 0 or 1"
#endif
#if MAP_CU < 1 || MAP_CU > 8
#error "MAP_CU must be in 1..8"
#endif
#if MAP_MAX_WIDTH < 64 || MAP_MAX_WIDTH > 2048 || MAP_MAX_WIDTH % 16 != 0
#error "MAP_MAX_WIDTH must be a multiple of 16 in 64..2048"
#endif

#if MAP_GATHER != 0 && MAP_GATHER != 1
#error "MAP_GATHER must be 0 or 1"
#endif

#ifdef LSD_CU
#if LSD_CU != MAP_CU
#error "LSD_CU and MAP_CU disagree"
#endif
#else
#define LSD_CU MAP_CU
#endif

/* Slow-part width for common/vector.h; the fast part uses the N-suffixed macros. */
#define LSD_VEC MAP_UNROLL
#define MAP_FU MAP_FAST_UNROLL

/* Longest scan (steps) a keypoint may need: a segment of at most 30 px, extended by one step at
 * each end and padded to 3 px, slides only inwards; 40 leaves margin. Longer -> code -4. */
#define MAP_MAX_STEPS 40
/* Samples of one scan: 4 to start (positions -2..1) and one per step. */
#define MAP_MAX_SAMPLES (MAP_MAX_STEPS + 4)

#endif /* LSD_MAPPING_PARAMS_H */
