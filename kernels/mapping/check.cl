/* kernels/mapping/check.cl -- mapping stage 3.2: keypoint and gradient check (window 0 -> 1).
 *
 * A 5x5 window slides over the keyframe, fed by row buffers in __local memory. For each output
 * pixel (x, y) it computes
 *   maxgrad  the 3x3 maximum of mag = sqrt(gxh^2 + gyh^2), gxh = 0.5 (I(x+1,y) - I(x-1,y)),
 *            gyh = 0.5 (I(x,y+1) - I(x,y-1)) (exactly kernels/pyramid/image.cl's pyramid_gradient
 *            and pyramid_max_gradient: mag is 0 on the one-pixel border, maxgrad is 0 there, the
 *            maximum is an fmax chain from 0 in the order dy = -1..1 outer, dx = -1..1 inner);
 *   gx, gy   the raw central differences I(x+1,y) - I(x-1,y), I(x,y+1) - I(x,y-1) (0 on the border);
 *   action   the dispatch decision (facts 7.2, 7.3), the first that applies of
 *            PASS (observation off, or x < 3, x >= w-3, y < 3, y >= h-3), INVALIDATE (valid and
 *            maxgrad < MIN_USE_GRAD), SKIP_GRAD (maxgrad < MIN_USE_GRAD), SKIP_BLACKLIST
 *            (blacklisted < MIN_BLACKLIST), SKIP_GOOD (valid, not re-activated and
 *            (int)next_stereo - (int)ref_id >= 1, C truncation), SKIP_TRACKING (use_tracking_flags
 *            and tracking_flags[(x >> 1) + (w >> 1) (y >> 1)] == 0), else UPDATE if valid, CREATE.
 * The hypothesis passes through unchanged.
 *
 * Row bookkeeping (design section 1): the stage consumes rows [a, b) = map_rows(bands, 0) and
 * emits rows [a', b') = map_rows(bands, 1). After the last block of input row r has been pushed,
 * output row r - 2 is emitted if it lies in [a', b'); after the last input row, if b == height,
 * rows b - 2 and b - 1 follow (map_window_due in common.h gives the rows due after each input row).
 *
 * Window-stage API (the fused kernel calls these; the state lives in __local memory):
 *   map_check_init(__local map_check_state *s, u)      once, before the first push
 *   map_check_push(s, row, bx, in)                     every input block, row-major
 *   map_check_emit(s, row, bx, u, tracking_flags, &out) every block of each row due
 *   map_window_due(r, r1, height, e0, e1, &first, &last) rows due after input row r
 * push stores the intensity of block (row, bx), keeps its hypothesis until the row is emitted,
 * and computes mag of row - 1 under the block (it needs rows row - 2 .. row, all present once
 * block bx of row has arrived). emit reads mag rows row - 1 .. row + 1 and intensity rows
 * row - 1 .. row + 1, so a row may be emitted as soon as the input row two below it is complete.
 * Rows outside the image, and buffer slots that hold no row yet, only ever reach results through
 * positions the border rule forces to 0.
 *
 * Channels  : ch_unpack_to_check   (map_unpacked) in,  rows [a, b) row-major, width / MAP_UNROLL
 *                                                       blocks per row
 *             ch_check_to_epipolar (map_checked)  out, rows [a', b') row-major
 * Arguments : u (map_update: width, height, observe, ref_id, reactivated, use_tracking_flags),
 *             bands (2 ints per compute unit), tracking_flags ((w >> 1) x (h >> 1) uchar, read
 *             only when u.use_tracking_flags, for the blocks that have a pixel that is not PASS)
 * Parameters: MAP_UNROLL, MAP_CU, MAP_MAX_WIDTH (row-buffer length)
 */
#include "mapping/channels.h"
#include "mapping/common.h"

/* one lane of padding each side of a buffered row: the window reads x - 1 .. x + 1 */
#define MAP_CHECK_PAD 1
#define MAP_CHECK_ROW (MAP_MAX_WIDTH + 2 * MAP_CHECK_PAD)
/* ring sizes: intensity rows row - 3 .. row (emit reads row - 3 .. row - 1 after a push of row,
 * the mag of row - 1 needs row - 2 .. row); mag rows row - 3 .. row - 1; hypotheses of the rows
 * still to be emitted, row - 2 .. row */
#define MAP_CHECK_IROWS 4
#define MAP_CHECK_MROWS 3
#define MAP_CHECK_HROWS 3

typedef struct {
    map_hyp hyp[MAP_CHECK_HROWS][MAP_MAX_WIDTH / MAP_UNROLL];
    float intensity[MAP_CHECK_IROWS][MAP_CHECK_ROW]; /* pixel x at [x + MAP_CHECK_PAD] */
    float mag[MAP_CHECK_MROWS][MAP_CHECK_ROW];       /* 0 on the border columns and in the pads */
    int width, height;
} map_check_state;
MAP_ROWS_DECLARE(map_check_state)

static inline void map_check_init(MAP_ROWS map_check_state *s, const map_update u)
{
    s->width = u.width;
    s->height = u.height;
    for (int r = 0; r < MAP_CHECK_IROWS; ++r)
        for (int i = 0; i < MAP_CHECK_ROW; ++i) s->intensity[r][i] = 0.0f;
    for (int r = 0; r < MAP_CHECK_MROWS; ++r)
        for (int i = 0; i < MAP_CHECK_ROW; ++i) s->mag[r][i] = 0.0f;
}

static inline void map_check_push(MAP_ROWS map_check_state *s, const int row, const int bx,
                                  const map_unpacked in)
{
    const int w = s->width;
    const int h = s->height;
    const int x0 = bx * MAP_UNROLL;
    s->hyp[row % MAP_CHECK_HROWS][bx] = in.h;
    MAP_ROWS float *cur = s->intensity[row % MAP_CHECK_IROWS] + MAP_CHECK_PAD + x0;
    VSTORE(in.intensity, cur);
    /* mag of row - 1 under this block (rows row - 2 .. row; row + 2 mod 4 == row - 2) */
    const int my = row - 1;
    MAP_ROWS const float *mid = s->intensity[(row + 3) % MAP_CHECK_IROWS] + MAP_CHECK_PAD + x0;
    MAP_ROWS const float *up = s->intensity[(row + 2) % MAP_CHECK_IROWS] + MAP_CHECK_PAD + x0;
    const vfloat gxh = 0.5f * (VLOAD(mid + 1) - VLOAD(mid - 1));
    const vfloat gyh = 0.5f * (in.intensity - VLOAD(up));
    const vfloat mag = sqrt(gxh * gxh + gyh * gyh);
    const vint x = map_lane_x(x0);
    const vint border = (x < 1) | (x > (vint)(w - 2)) | ((vint)my < 1) | ((vint)my > (vint)(h - 2));
    VSTORE(VSEL(mag, (vfloat)0.0f, border),
           s->mag[(row + 2) % MAP_CHECK_MROWS] + MAP_CHECK_PAD + x0);
}

static inline void map_check_emit(MAP_ROWS map_check_state *s, const int row, const int bx,
                                  const map_update u,
                                  __global const uchar *restrict tracking_flags, map_checked *out)
{
    const int w = u.width;
    const int h = u.height;
    const int x0 = bx * MAP_UNROLL;
    const vint x = map_lane_x(x0);
    const vint yv = (vint)row;
    const vint border = (x < 1) | (x > (vint)(w - 2)) | (yv < 1) | (yv > (vint)(h - 2));

    /* maxgrad: 3x3 fmax chain over mag, rows outside 1 .. h-2 counting as 0 */
    vfloat m = (vfloat)0.0f;
    UNROLL_LOOP(3)
    for (int dy = -1; dy <= 1; ++dy) {
        const int yy = row + dy;
        const vint row_out = ((vint)yy < 1) | ((vint)yy > (vint)(h - 2));
        MAP_ROWS const float *mr =
            s->mag[(yy + MAP_CHECK_MROWS) % MAP_CHECK_MROWS] + MAP_CHECK_PAD + x0;
        UNROLL_LOOP(3)
        for (int dx = -1; dx <= 1; ++dx)
            m = VMAXF(m, VSEL(VLOAD(mr + dx), (vfloat)0.0f, row_out)); /* m is never NaN */
    }
    /* raw central differences */
    MAP_ROWS const float *mid = s->intensity[row % MAP_CHECK_IROWS] + MAP_CHECK_PAD + x0;
    MAP_ROWS const float *up =
        s->intensity[(row + MAP_CHECK_IROWS - 1) % MAP_CHECK_IROWS] + MAP_CHECK_PAD + x0;
    MAP_ROWS const float *down = s->intensity[(row + 1) % MAP_CHECK_IROWS] + MAP_CHECK_PAD + x0;
    const vfloat gx = VLOAD(mid + 1) - VLOAD(mid - 1);
    const vfloat gy = VLOAD(down) - VLOAD(up);

    const map_hyp hy = s->hyp[row % MAP_CHECK_HROWS][bx];
    out->h = hy;
    out->maxgrad = VSEL(m, (vfloat)0.0f, border);
    out->gx = VSEL(gx, (vfloat)0.0f, border);
    out->gy = VSEL(gy, (vfloat)0.0f, border);

    /* dispatch, lowest priority first, each rule overriding the ones below it */
    const vint pass = ((vint)u.observe == 0) | (x < 3) | (x >= (vint)(w - 3)) | (yv < 3) |
                      (yv >= (vint)(h - 3));
    /* refPixelWasGood of each lane: (x >> 1, y >> 1) of the half-resolution grid. Read only
     * with use_tracking_flags and for a block with a lane that is not PASS, which puts the row
     * inside 3 .. h - 4 and every lane's entry inside the grid. */
    vint tfv = (vint)1;
    if (u.use_tracking_flags && VANY(pass == 0)) {
        __global const uchar *fr = tracking_flags + (x0 >> 1) + (w >> 1) * (row >> 1);
#if LSD_VEC == 16
        const uchar8 f8 = VLOADN(8, fr); /* lanes 2k, 2k + 1 share entry k */
        tfv = VCONVERT(int, VSHUFFLE2_16(f8, f8, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7));
#else /* lane l reads entry l >> 1 (x0 is even with 2+ lanes), as a vector literal */
        tfv = VCONVERT(int, VGATHERN(LSD_VEC, uchar, fr, VIOTA >> 1));
#endif
    }
    const vint valid = hy.valid != 0;
    const vint low_grad = out->maxgrad < LSD_MIN_USE_GRAD;
    const vint due = (VCONVERT(int, hy.next_stereo) - (vint)(int)u.ref_id) >= 1;
    vint act = VSEL((vint)MAP_ACT_CREATE, (vint)MAP_ACT_UPDATE, valid);
    act = VSEL(act, (vint)MAP_ACT_SKIP_TRACKING,
                 ((vint)u.use_tracking_flags != 0) & (tfv == 0));
    act = VSEL(act, (vint)MAP_ACT_SKIP_GOOD, valid & ((vint)u.reactivated == 0) & due);
    act = VSEL(act, (vint)MAP_ACT_SKIP_BLACKLIST, hy.blacklisted < LSD_MIN_BLACKLIST);
    act = VSEL(act, (vint)MAP_ACT_SKIP_GRAD, low_grad);
    act = VSEL(act, (vint)MAP_ACT_INVALIDATE, valid & low_grad);
    act = VSEL(act, (vint)MAP_ACT_PASS, pass);
    out->action = act;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_check(const map_update u, __global const int *restrict bands,
                            __global const uchar *restrict tracking_flags
                            CH_IN(ch_unpack_to_check, map_unpacked)
                            CH_OUT(ch_check_to_epipolar, map_checked))
{
    MAP_ROWS_STATE(map_check_state, st);
    CH_OPEN(ch_unpack_to_check);
    CH_OPEN(ch_check_to_epipolar);
    int r0, r1, e0, e1;
    map_rows(bands, 0, u.height, &r0, &r1);
    map_rows(bands, 1, u.height, &e0, &e1);
    const int nbx = u.width / MAP_UNROLL;
    map_check_init(MAP_ROWS_REF(st), u);
    for (int r = r0; r < r1; ++r) {
        PIPELINE_LOOP
        for (int bx = 0; bx < nbx; ++bx) {
            map_unpacked in;
            CH_READ(ch_unpack_to_check, in);
            map_check_push(MAP_ROWS_REF(st), r, bx, in);
        }
        int first, last;
        map_window_due(r, r1, u.height, e0, e1, &first, &last);
        for (int e = first; e <= last; ++e) {
            PIPELINE_LOOP
            for (int bx = 0; bx < nbx; ++bx) {
                map_checked out;
                map_check_emit(MAP_ROWS_REF(st), e, bx, u, tracking_flags, &out);
                CH_WRITE(ch_check_to_epipolar, out);
            }
        }
    }
    CH_CLOSE_READ(ch_unpack_to_check);
    CH_CLOSE_WRITE(ch_check_to_epipolar);
}
#endif
