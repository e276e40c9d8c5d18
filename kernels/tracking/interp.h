/* kernels/tracking/interp.h -- the body of tracking stage interp.cl:
 * frame-cache fetch and bilinear interpolation of one block.
 *
 * Shared by the tracking pipeline (kernels/tracking/interp.cl, fused.cl) and the Sim(3)
 * alignment pipeline (kernels/sim3/), whose stages wrap it with their own channels. It needs only
 * the element types and the vector layer: the includer's params header sets TRACK_UNROLL,
 * TRACK_FIXED_POINT and TRACK_GATHER (kernels/sim3/params.h maps its SIM3_* values onto them).
 * The formulas and the layout are documented in kernels/tracking/interp.cl.
 *
 * TRACK_INTERP_STAGE(READ_UV, WRITE_S) is the whole body of an interp stage kernel with
 * arguments n_blk, frame and width: ch_project_to_interp (track_uv) in, ch_interp_to_residual
 * (track_sample) out, n_blk blocks per compute unit (both pipelines name these channels alike).
 * READ_UV and WRITE_S are the stage's channel operations on `uv` and `s`, spelt in the stage file
 * (as MAP_WINDOW_STAGE's, kernels/mapping/window.h) so that the backend tests see them there.
 */
#ifndef LSD_TRACKING_INTERP_H
#define LSD_TRACKING_INTERP_H

#include "common/channels.h"
#include "tracking/types.h"

static inline void track_interp_block(__global const track_pixel *restrict frame, const int width,
                                      const track_uv uv, track_sample *s)
{
    /* floor for the positive coordinates that reach here (valid: u, v > 1; invalid: 2), as a
     * truncating conversion, which compilers inline (PoCL 3.0 calls a library floor) */
    const vfloat x0f = VCONVERT(float, VCONVERT(int, uv.u));
    const vfloat y0f = VCONVERT(float, VCONVERT(int, uv.v));
    const vfloat fx = uv.u - x0f;
    const vfloat fy = uv.v - y0f;
    vpixel win[4][4]; /* win[r][c]: pixel (x0 - 1 + c, y0 - 1 + r) of every lane */
#if TRACK_GATHER == 0
    /* lane by lane: 4 row reads of 4 pixels each, into private arrays */
    int xs[LSD_VEC], ys[LSD_VEC];
    VSTORE(VCONVERT(int, x0f), xs);
    VSTORE(VCONVERT(int, y0f), ys);
    track_pixel lanes[4][4][LSD_VEC];
    VLANE_LOOP(l) {
        __global const track_pixel *origin =
            frame + (size_t)(ys[l] - 1) * (size_t)width + (size_t)(xs[l] - 1);
        UNROLL_LOOP(4)
        for (int r = 0; r < 4; ++r) {
            const track_pixel4 row = VLOADN(4, origin + r * width);
            lanes[r][0][l] = row.s0;
            lanes[r][1][l] = row.s1;
            lanes[r][2][l] = row.s2;
            lanes[r][3][l] = row.s3;
        }
    }
    UNROLL_LOOP(4)
    for (int r = 0; r < 4; ++r) {
        UNROLL_LOOP(4)
        for (int c = 0; c < 4; ++c) win[r][c] = VLOAD(lanes[r][c]);
    }
#else
    /* each of the 16 vectors a vector literal of its lanes' pixel loads: no private array, whose
     * reload as a vector fails store-to-load forwarding after the lane loop above wrote it one
     * pixel at a time (measured on AMD Zen 3, AVX2: the hottest instructions of the tracking
     * core; this form: -25 to -30 % per frame) */
    const vint origin = (VCONVERT(int, y0f) - 1) * width + (VCONVERT(int, x0f) - 1);
    UNROLL_LOOP(4)
    for (int r = 0; r < 4; ++r) {
        UNROLL_LOOP(4)
        for (int c = 0; c < 4; ++c)
            win[r][c] = VGATHERN(LSD_VEC, TRACK_PIXEL_T, frame + (r * width + c), origin);
    }
#endif
#if TRACK_FIXED_POINT
    vint w[4][4];
    UNROLL_LOOP(4)
    for (int r = 0; r < 4; ++r) {
        UNROLL_LOOP(4)
        for (int c = 0; c < 4; ++c) w[r][c] = VCONVERT(int, win[r][c]);
    }
    const vint ax = VCONVERT(int, fx * 256.0f); /* truncation */
    const vint ay = VCONVERT(int, fy * 256.0f);
    const vint bx = 256 - ax;
    const vint by = 256 - ay;
    /* horizontal pass, exact: Q8.16 (gradients as raw differences, halved at the end) */
    const vint i0 = bx * w[1][1] + ax * w[1][2];
    const vint i1 = bx * w[2][1] + ax * w[2][2];
    const vint gx0 = bx * (w[1][2] - w[1][0]) + ax * (w[1][3] - w[1][1]);
    const vint gx1 = bx * (w[2][2] - w[2][0]) + ax * (w[2][3] - w[2][1]);
    const vint gy0 = bx * (w[2][1] - w[0][1]) + ax * (w[2][2] - w[0][2]);
    const vint gy1 = bx * (w[3][1] - w[1][1]) + ax * (w[3][2] - w[1][2]);
    /* vertical pass */
    const vfloat fby = VCONVERT(float, by);
    const vfloat fay = VCONVERT(float, ay);
    s->intensity = (fby * VCONVERT(float, i0) + fay * VCONVERT(float, i1)) * (1.0f / 16777216.0f);
    s->gx = (fby * VCONVERT(float, gx0) + fay * VCONVERT(float, gx1)) * (0.5f / 16777216.0f);
    s->gy = (fby * VCONVERT(float, gy0) + fay * VCONVERT(float, gy1)) * (0.5f / 16777216.0f);
#else
    vfloat w[4][4];
    UNROLL_LOOP(4)
    for (int r = 0; r < 4; ++r) {
        UNROLL_LOOP(4)
        for (int c = 0; c < 4; ++c) w[r][c] = win[r][c];
    }
    const vfloat bx = 1.0f - fx;
    const vfloat by = 1.0f - fy;
    const vfloat i0 = bx * w[1][1] + fx * w[1][2];
    const vfloat i1 = bx * w[2][1] + fx * w[2][2];
    const vfloat gx0 = bx * (0.5f * (w[1][2] - w[1][0])) + fx * (0.5f * (w[1][3] - w[1][1]));
    const vfloat gx1 = bx * (0.5f * (w[2][2] - w[2][0])) + fx * (0.5f * (w[2][3] - w[2][1]));
    const vfloat gy0 = bx * (0.5f * (w[2][1] - w[0][1])) + fx * (0.5f * (w[2][2] - w[0][2]));
    const vfloat gy1 = bx * (0.5f * (w[3][1] - w[1][1])) + fx * (0.5f * (w[3][2] - w[1][2]));
    s->intensity = by * i0 + fy * i1;
    s->gx = by * gx0 + fy * gx1;
    s->gy = by * gy0 + fy * gy1;
#endif
    s->valid = uv.valid;
}

#define TRACK_INTERP_STAGE(READ_UV, WRITE_S)                                                       \
    CH_OPEN(ch_project_to_interp);                                                                 \
    CH_OPEN(ch_interp_to_residual);                                                                \
    PIPELINE_LOOP                                                                                  \
    for (uint i = 0; i < n_blk; ++i) {                                                             \
        track_uv uv;                                                                               \
        track_sample s;                                                                            \
        READ_UV;                                                                                   \
        track_interp_block(frame, width, uv, &s);                                                  \
        WRITE_S;                                                                                   \
    }                                                                                              \
    CH_CLOSE_READ(ch_project_to_interp);                                                           \
    CH_CLOSE_WRITE(ch_interp_to_residual)

#endif /* LSD_TRACKING_INTERP_H */
