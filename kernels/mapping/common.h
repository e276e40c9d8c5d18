/* kernels/mapping/common.h -- codes, row bands and small helpers shared by the mapping stages.
 *
 * Mirrored in host/mapping/codes.py (a test checks that they agree).
 */
#ifndef LSD_MAPPING_COMMON_H
#define LSD_MAPPING_COMMON_H

#include "mapping/types.h"
#include "common/channels.h"
#include "common/lsd_constants.h"

/* Where the window stages keep their row rings (check, fill, regularise; fused.cl all three):
 * in __local memory (MAP_ROWS_GLOBAL 0, the default), or, for row buffers longer than the
 * device's __local memory holds (host/mapping/pipeline.py decides from the kernels' measured
 * need), in a program-scope __global array with one state per compute unit (MAP_ROWS_GLOBAL 1;
 * OpenCL C 2.0, built with -cl-std=CL2.0). The same code reads and writes either, so the results
 * are the same (tests/test_sizes.py). MAP_ROWS_DECLARE(T) after a state type declares the array,
 * MAP_ROWS_STATE(T, name) the state of one compute unit in a kernel, MAP_ROWS_REF(name) its
 * pointer, and MAP_ROWS is the pointers' address space. */
#ifndef MAP_ROWS_GLOBAL
#define MAP_ROWS_GLOBAL 0
#endif
#if MAP_ROWS_GLOBAL != 0 && MAP_ROWS_GLOBAL != 1
#error "MAP_ROWS_GLOBAL must be 0 (row rings in __local memory) or 1 (__global)"
#endif
#if MAP_ROWS_GLOBAL
#define MAP_ROWS __global
#define MAP_ROWS_DECLARE(T) __global T T##_per_cu[LSD_CU];
#define MAP_ROWS_STATE(T, name) __global T *const name = &T##_per_cu[LSD_CU_ID]
#define MAP_ROWS_REF(name) (name)
#else
#define MAP_ROWS __local
#define MAP_ROWS_DECLARE(T)
#define MAP_ROWS_STATE(T, name) __local T name
#define MAP_ROWS_REF(name) (&name)
#endif

/* --- dispatch decision of the keypoint check (facts 7.2, 7.3) ---------------------------- */
#define MAP_ACT_PASS 0            /* outside the observed area, or observation off */
#define MAP_ACT_INVALIDATE 1      /* valid, but maxGrad < minUseGrad: drop the hypothesis */
#define MAP_ACT_SKIP_GRAD 2       /* no hypothesis and maxGrad < minUseGrad */
#define MAP_ACT_SKIP_BLACKLIST 3  /* blacklisted < MIN_BLACKLIST */
#define MAP_ACT_SKIP_GOOD 4       /* update not due: (int)nextStereoFrameMinID > reference id */
#define MAP_ACT_SKIP_TRACKING 5   /* the reference frame's refPixelWasGood is false here */
#define MAP_ACT_CREATE 6
#define MAP_ACT_UPDATE 7

/* --- stereo codes (facts 7.5; >= 0 is success) ---------------------------------------- */
#define MAP_CODE_OK 0
#define MAP_CODE_OOB (-1)         /* out of bounds / geometry */
#define MAP_CODE_FAILED (-2)      /* ambiguous */
#define MAP_CODE_NOT_FOUND (-3)   /* error too large */
#define MAP_CODE_ARITH (-4)       /* NaN / inf */
#define MAP_CODE_EPL (-5)         /* makeAndCheckEPL rejected the pixel (no state change) */
#define MAP_CODE_NONE (-6)        /* no stereo attempted (action is not create / update) */
#define MAP_CODE_SCAN 1           /* only between epipolar and depth: a job is in the fast part */

/* --- op-code written into the record: low 5 bits the observation outcome, high bits flags -- */
#define MAP_OP_NONE 0
#define MAP_OP_INVALIDATED 1      /* MAP_ACT_INVALIDATE */
#define MAP_OP_SKIP_GRAD 2
#define MAP_OP_SKIP_BLACKLIST 3
#define MAP_OP_SKIP_GOOD 4
#define MAP_OP_SKIP_TRACKING 5
#define MAP_OP_CREATE_EPL 6       /* create attempted, epipolar line rejected */
#define MAP_OP_UPDATE_EPL 7       /* update attempted, epipolar line rejected */
#define MAP_OP_CREATED 8
#define MAP_OP_CREATE_OOB 9       /* create failed with -1 */
#define MAP_OP_CREATE_FAILED 10   /* -2 (blacklisted -= 1) */
#define MAP_OP_CREATE_NOT_FOUND 11 /* -3 (blacklisted -= 1) */
#define MAP_OP_CREATE_ARITH 12    /* -4 */
#define MAP_OP_CREATE_VAR 13      /* success but variance > MAX_VAR */
#define MAP_OP_UPDATED 14         /* EKF fusion */
#define MAP_OP_UPDATE_OOB 15      /* -1: nothing changes */
#define MAP_OP_UPDATE_FAILED 16   /* -2: validity -= 5, variance *= 1.1, maybe removed */
#define MAP_OP_UPDATE_NOT_FOUND 17 /* -3 */
#define MAP_OP_UPDATE_ARITH 18    /* -4 */
#define MAP_OP_UPDATE_INCONSISTENT 19 /* variance *= 1.1, maybe removed */
#define MAP_OP_OUTCOMES 20        /* number of outcome codes */
#define MAP_OP_OUTCOME_MASK 31
#define MAP_OP_FILLED 32          /* hole filled in this update */
#define MAP_OP_REG_REMOVED 64     /* removed by regularisation (validity sum < 24) */
#define MAP_OP_OCCLUDED 128       /* removed as occluded (regularisation with occlusion removal) */

/* --- statistics written by the pack stage, per compute unit (MAP_STATS ints) ------------ */
#define MAP_STAT_OUTCOME 0                          /* [0, 20): pixels per outcome code */
#define MAP_STAT_FILLED (MAP_OP_OUTCOMES)           /* 20 */
#define MAP_STAT_REG_REMOVED (MAP_OP_OUTCOMES + 1)  /* 21 */
#define MAP_STAT_OCCLUDED (MAP_OP_OUTCOMES + 2)     /* 22 */
#define MAP_STAT_VALID (MAP_OP_OUTCOMES + 3)        /* 23: valid pixels after the update */
#define MAP_STAT_DEPTH_SET (MAP_OP_OUTCOMES + 4)    /* 24: pixels written to the tracking depth */
#define MAP_STAT_STEPS (MAP_OP_OUTCOMES + 5)        /* 25: histogram of scan steps, 0..MAX_STEPS */
#define MAP_STATS (MAP_STAT_STEPS + MAP_MAX_STEPS + 1)
/* float statistics, per output row (MAP_FSTATS floats per row; the host adds the rows in order) */
#define MAP_FSTAT_SIDEPTH_VALID 0  /* sum of smoothed idepth over valid pixels (normalisation) */
#define MAP_FSTAT_SIDEPTH_SET 1    /* sum of the written tracking idepth (meanIdepth) */
#define MAP_FSTATS 2

/* --- row bands ----------------------------------------------------------------------------
 * Compute unit c produces output rows [o0, o1) = bands[2c], bands[2c+1]. Each of the three
 * 5x5 windows (keypoint check, fill holes, regularise) consumes two rows more on each side than
 * it produces, so a stage at depth k (0: unpack and check input, 1: check output and all
 * per-pixel stages, 2: fill output, 3: regularise output and pack) works on rows
 * [max(0, o0 - 2 (3 - k)), min(h, o1 + 2 (3 - k))). Bands start at 0 or at row >= 6. */
static inline void map_rows(__global const int *restrict bands, const int depth, const int height,
                            int *r0, int *r1)
{
    const int o0 = bands[2 * LSD_CU_ID];
    const int o1 = bands[2 * LSD_CU_ID + 1];
    const int halo = 2 * (3 - depth);
    *r0 = max(0, o0 - halo);
    *r1 = min(height, o1 + halo);
}

/* UNZERO (facts 1.5): push a value away from 0 to at least +-1e-10, keeping its sign. */
static inline float map_unzero(const float v)
{
    return v < 0.0f ? (v > -LSD_DIVISION_EPS ? -LSD_DIVISION_EPS : v)
                    : (v < LSD_DIVISION_EPS ? LSD_DIVISION_EPS : v);
}
static inline vfloat map_unzero_v(const vfloat v)
{
    const vfloat eps = (vfloat)LSD_DIVISION_EPS;
    return VSEL(VSEL(v, eps, v < eps), VSEL(v, -eps, v > -eps), v < 0.0f);
}

/* Bilinear interpolation as LSD-SLAM does it (x, y >= 0; (x, y) and (x + 1, y + 1) in the image):
 * ix = (int)x, dx = x - ix, and the four-term weighted sum in this order. */
static inline float map_interp(__global const float *restrict img, const int width, const float x,
                               const float y)
{
    const int ix = (int)x;
    const int iy = (int)y;
    const float dx = x - (float)ix;
    const float dy = y - (float)iy;
    const float dxdy = dx * dy;
    __global const float *bp = img + (size_t)iy * width + ix;
    return dxdy * bp[1 + width] + (dy - dxdy) * bp[width] + (dx - dxdy) * bp[1] +
           (1.0f - dx - dy + dxdy) * bp[0];
}

/* The random-access caches (keyframe image for the keyframe samples, reference frame for the
 * scan): float pixels, or Q8.8 with fixed-point interpolation. map_interp_cache and the fast
 * part's fetch + subpixel pair compute the same value for the same position:
 *   float: the LSD-SLAM formula above;
 *   fixed: ax = (int)(dx * 256), ay = (int)(dy * 256) (truncation), an exact integer horizontal
 *          pass h0 = (256 - ax) p00 + ax p01, h1 = (256 - ax) p10 + ax p11 (Q8.16, < 2^24), then
 *          ((float)(256 - ay) * (float)h0 + (float)ay * (float)h1) * 2^-24. */
#if MAP_FIXED_POINT
#define MAP_CACHE_T ushort
#else
#define MAP_CACHE_T float
#endif
typedef MAP_CACHE_T map_cache_t;

#if MAP_GATHER == 0
/* The 2x2 windows of lanes 0 .. n - 1 (n <= 8): q00 = img(x, y), q01 = img(x + 1, y), q10 =
 * img(x, y + 1), q11 = img(x + 1, y + 1) at x = xs[l], y = ys[l] (int offsets: 32-bit gathers). */
static inline void map_gather_lanes(__global const map_cache_t *restrict img, const int width,
                                    const int *xs, const int *ys, const int n, map_cache_t *q00,
                                    map_cache_t *q01, map_cache_t *q10, map_cache_t *q11)
{
    for (int l = 0; l < n; ++l) {
        __global const map_cache_t *bp = img + (ys[l] * width + xs[l]);
        q00[l] = bp[0];
        q01[l] = bp[1];
        q10[l] = bp[width];
        q11[l] = bp[width + 1];
    }
}

/* MAP_GATHER 0 -- MAP_GATHER_WINDOW(n, img, width, ix, iy, p00, p01, p10, p11): the 2x2 windows
 * of n lanes (VTYPEN(int, n) positions) as four VTYPEN(MAP_CACHE_T, n) vectors, by a loop over
 * the lanes into private arrays. LLVM vectorises the lane loop 8 lanes wide (256-bit hardware
 * gathers with AVX2 and AVX-512 where the target's gathers are fast, e.g. Intel Xeon), so 16
 * lanes are gathered as two halves into separate arrays: a 16-lane reload of one array written
 * by two 8-lane stores would defeat store-to-load forwarding (measured: the hottest stall of the
 * fast part on PoCL 3.0), while an 8-lane array written and read whole stays in registers. */
#define MAP_GATHER_HALF(n, img, width, ix, iy, a00, a01, a10, a11)                               \
    int a00##_x[n], a00##_y[n];                                                                  \
    VSTOREN(n, ix, a00##_x);                                                                     \
    VSTOREN(n, iy, a00##_y);                                                                     \
    map_cache_t a00[n], a01[n], a10[n], a11[n];                                                  \
    map_gather_lanes(img, width, a00##_x, a00##_y, n, a00, a01, a10, a11);
#define MAP_GATHER_WINDOW_SMALL(n, img, width, ix, iy, p00, p01, p10, p11)                       \
    {                                                                                            \
        MAP_GATHER_HALF(n, img, width, ix, iy, g00, g01, g10, g11)                               \
        p00 = VLOADN(n, g00);                                                                    \
        p01 = VLOADN(n, g01);                                                                    \
        p10 = VLOADN(n, g10);                                                                    \
        p11 = VLOADN(n, g11);                                                                    \
    }
#define MAP_GATHER_WINDOW_1(...) MAP_GATHER_WINDOW_SMALL(1, __VA_ARGS__)
#define MAP_GATHER_WINDOW_2(...) MAP_GATHER_WINDOW_SMALL(2, __VA_ARGS__)
#define MAP_GATHER_WINDOW_4(...) MAP_GATHER_WINDOW_SMALL(4, __VA_ARGS__)
#define MAP_GATHER_WINDOW_8(...) MAP_GATHER_WINDOW_SMALL(8, __VA_ARGS__)
#define MAP_GATHER_WINDOW_16(img, width, ix, iy, p00, p01, p10, p11)                             \
    {                                                                                            \
        MAP_GATHER_HALF(8, img, width, (ix).lo, (iy).lo, g00, g01, g10, g11)                     \
        MAP_GATHER_HALF(8, img, width, (ix).hi, (iy).hi, h00, h01, h10, h11)                     \
        p00 = (VTYPEN(MAP_CACHE_T, 16))(VLOADN(8, g00), VLOADN(8, h00));                         \
        p01 = (VTYPEN(MAP_CACHE_T, 16))(VLOADN(8, g01), VLOADN(8, h01));                         \
        p10 = (VTYPEN(MAP_CACHE_T, 16))(VLOADN(8, g10), VLOADN(8, h10));                         \
        p11 = (VTYPEN(MAP_CACHE_T, 16))(VLOADN(8, g11), VLOADN(8, h11));                         \
    }
#define MAP_GATHER_WINDOW(n, ...) LSD_CAT(MAP_GATHER_WINDOW_, n)(__VA_ARGS__)
#else
/* MAP_GATHER 1 -- the same windows, each vector built from its lanes' loads as a vector literal,
 * so that it never goes through a private array. For targets whose hardware gathers are slow and
 * which LLVM therefore gives scalar loads (AMD Zen 3, AVX2): there the lane loop above writes its
 * arrays 4 lanes at a time and the 8-lane reload fails store-to-load forwarding (measured with
 * perf on PoCL 3.0: the hottest instruction of the fast part; this form: -7 % per update with
 * MAP_UNROLL 8). Where the loop becomes hardware gathers (the Xeon the default tuning was
 * measured on) this form, 4 n loads and lane inserts, was not measured: the loop stays default. */
/* One base pointer per corner, so that the lane's offset is the whole index (the +1 of a corner
 * folds into the load's address instead of an add and a sign extension per lane). */
#define MAP_GATHER_WINDOW(n, img, width, ix, iy, p00, p01, p10, p11)                             \
    {                                                                                            \
        const VTYPEN(int, n) map_g_o = (iy) * (width) + (ix);                                    \
        p00 = VGATHERN(n, MAP_CACHE_T, (img), map_g_o);                                          \
        p01 = VGATHERN(n, MAP_CACHE_T, (img) + 1, map_g_o);                                      \
        p10 = VGATHERN(n, MAP_CACHE_T, (img) + (width), map_g_o);                                \
        p11 = VGATHERN(n, MAP_CACHE_T, (img) + (width) + 1, map_g_o);                            \
    }
#endif

static inline float map_interp_cache(__global const map_cache_t *restrict img, const int width,
                                     const float x, const float y)
{
#if MAP_FIXED_POINT
    const int ix = (int)x;
    const int iy = (int)y;
    const int ax = (int)((x - (float)ix) * 256.0f);
    const int ay = (int)((y - (float)iy) * 256.0f);
    __global const ushort *bp = img + (size_t)iy * width + ix;
    const int h0 = (256 - ax) * (int)bp[0] + ax * (int)bp[1];
    const int h1 = (256 - ax) * (int)bp[width] + ax * (int)bp[width + 1];
    return ((float)(256 - ay) * (float)h0 + (float)ay * (float)h1) * (1.0f / 16777216.0f);
#else
    return map_interp(img, width, x, y);
#endif
}

/* map_interp_cache for the MAP_UNROLL lanes of a block, bit-identical to it per lane: the four
 * pixels of each lane are gathered, the weights and the weighted sum are lane-parallel. Lanes
 * whose `active` mask is clear read pixel (0, 0) and return 0. */
static inline vfloat map_interp_cache_v(__global const map_cache_t *restrict img, const int width,
                                        const vfloat x, const vfloat y, const vint active)
{
    const vint ix = VSEL((vint)0, VCONVERT(int, x), active);
    const vint iy = VSEL((vint)0, VCONVERT(int, y), active);
    VTYPE(MAP_CACHE_T) q00, q01, q10, q11;
    MAP_GATHER_WINDOW(LSD_VEC, img, width, ix, iy, q00, q01, q10, q11);
    const vfloat dx = x - VCONVERT(float, ix);
    const vfloat dy = y - VCONVERT(float, iy);
#if MAP_FIXED_POINT
    const vint ax = VCONVERT(int, dx * 256.0f);
    const vint ay = VCONVERT(int, dy * 256.0f);
    const vint h0 = (256 - ax) * VCONVERT(int, q00) + ax * VCONVERT(int, q01);
    const vint h1 = (256 - ax) * VCONVERT(int, q10) + ax * VCONVERT(int, q11);
    const vfloat v = (VCONVERT(float, 256 - ay) * VCONVERT(float, h0) +
                      VCONVERT(float, ay) * VCONVERT(float, h1)) * (1.0f / 16777216.0f);
#else
    const vfloat dxdy = dx * dy;
    const vfloat v = dxdy * q11 + (dy - dxdy) * q10 + (dx - dxdy) * q01 +
                     (1.0f - dx - dy + dxdy) * q00;
#endif
    return VSEL((vfloat)0.0f, v, active);
}

/* pixel x of each lane of the block starting at x0 */
static inline vint map_lane_x(const int x0)
{
    return (vint)x0 + VIOTA;
}

/* The rows a 5x5 window stage (check, fill, regularise) emits once input row r of its band
 * [r0, r1) is complete: *first .. *last (none if *first > *last), clipped to its output rows
 * [e0, e1). Output row r - 2 needs input rows up to r; after the image's last row, the bottom
 * band also emits its last two rows. */
static inline void map_window_due(const int r, const int r1, const int height, const int e0,
                                  const int e1, int *first, int *last)
{
    *first = max(r - 2, e0);
    *last = min((r == r1 - 1 && r1 == height) ? r : r - 2, e1 - 1);
}

#endif /* LSD_MAPPING_COMMON_H */
