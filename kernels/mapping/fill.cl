/* kernels/mapping/fill.cl -- mapping stage 3.10: fill holes (facts 8.1), a 5x5 window stage.
 *
 * For a pixel with 3 <= x < w - 2, 3 <= y < h - 2 that is invalid in the input and has
 * maxgrad >= MIN_USE_GRAD (5): V = sum of the validity of the VALID pixels of its 5x5 window
 * (int). If (blacklisted >= -1 && V > 30) || V > 100 it gets a new hypothesis {valid 1,
 * blacklisted 0, next 0, validity 0, idepth UNZERO(sumD / sumW), var 0.125, sidepth = svar = -1}
 * and opcode |= OP_FILLED, where sumD += idepth / var and sumW += 1 / var over the valid pixels
 * of the window, dy = -2..2 outer, dx = -2..2 inner. Every other pixel leaves unchanged, and so
 * does every pixel when !u.fill (the window latency and row bookkeeping stay the same). All reads
 * see the input (pre-fill) values. Window cells outside the image never matter (the filled
 * range keeps the window inside).
 *
 * Channels  : ch_integrate_to_fill (map_px) in: rows [a, b) at window depth 1;
 *             ch_fill_to_regularize (map_px) out: rows [a', b') at depth 2 (a' = a + 2 unless
 *             a == 0, b' = b - 2 unless b == h); blocks of MAP_UNROLL pixels, row-major.
 *             Output row r - 2 is emitted after the last block of input row r; after the last
 *             input row of the image's bottom band rows h - 2 and h - 1 follow.
 * Arguments : u (map_update: fill, width, height; width <= MAP_MAX_WIDTH, else the kernel reads
 *             nothing and the host's channel check reports it), bands (2 ints per compute unit)
 * Parameters: MAP_UNROLL, MAP_CU, MAP_MAX_WIDTH (row-buffer length)
 *
 * Function API (the fused kernel calls these; the state lives in __local memory):
 *   __local map_fill_state st;                     one per compute unit (kernel scope)
 *   map_fill_init(&st, u)                          once, before the first push
 *   map_fill_push(&st, row, bx, px)                every input block, in stream order
 *   MAP_WINDOW_DUE_ROWS(e, r, r1, height, e0, e1)  after input row r is complete: the rows due
 *   map_fill_emit(&st, row, bx, u, &out)           every block of each row due, bx in order
 * Row buffers and the kernel's driver loop: kernels/mapping/window.h (the window fields valid,
 * validity, idepth, var and the window's terms in the ring of 5 rows, the other fields pending).
 *
 * Reference : host/reference/mapping/fill.py. Launcher: host/mapping/fill.py.
 */
#include "mapping/channels.h"
#include "mapping/window.h"

typedef struct {
    /* window fields, ring of MAP_WINDOW_ROWS rows: [map_window_at(row, x)] */
    int valid[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    int validity[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float idepth[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float var[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    /* idepth / var and 1 / var of every pushed pixel: the window's terms, computed once per
     * pixel instead of at each of its 25 uses (the same values) */
    float wd[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float wi_[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    map_window_pending pending; /* the other fields: [map_window_pending_at(row, x)] */
} map_fill_state;
MAP_ROWS_DECLARE(map_fill_state)

/* Mark the padding cells of every window row invalid (only lanes whose result is discarded
 * read them, but their values are then defined). */
static inline void map_fill_init(MAP_ROWS map_fill_state *st, const map_update u)
{
    for (int k = 0; k < MAP_WINDOW_PAD_CELLS; ++k) {
        const int i = map_window_pad_cell(k, u.width);
        st->valid[i] = 0;
        st->validity[i] = 0;
        st->idepth[i] = 0.0f;
        st->var[i] = 1.0f;
    }
}

/* Store input block bx of row `row`. */
static inline void map_fill_push(MAP_ROWS map_fill_state *st, const int row, const int bx,
                                 const map_px p)
{
    const int x0 = bx * MAP_UNROLL;
    const int wi = map_window_at(row, x0);
    VSTORE(p.h.valid, st->valid + wi);
    VSTORE(p.h.validity, st->validity + wi);
    VSTORE(p.h.idepth, st->idepth + wi);
    VSTORE(p.h.var, st->var + wi);
    if (VANY(p.h.valid != 0)) { /* the window only ever uses the weights of valid pixels */
        VSTORE(p.h.idepth / p.h.var, st->wd + wi);
        VSTORE(1.0f / p.h.var, st->wi_ + wi);
    }
    map_window_keep(&st->pending, map_window_pending_at(row, x0), p);
}

/* Output block bx of row `row` (its input rows row - 2 .. row + 2 must have been pushed when
 * the row is inside the filled range). */
static inline void map_fill_emit(MAP_ROWS const map_fill_state *st, const int row, const int bx,
                                 const map_update u, map_px *out)
{
    const int x0 = bx * MAP_UNROLL;
    const int wi = map_window_at(row, x0);
    out->h.valid = VLOAD(st->valid + wi);
    out->h.validity = VLOAD(st->validity + wi);
    out->h.idepth = VLOAD(st->idepth + wi);
    out->h.var = VLOAD(st->var + wi);
    map_window_restore(&st->pending, map_window_pending_at(row, x0), out);
    if (!u.fill || row < 3 || row >= u.height - 2) return;

    const vint x = map_lane_x(x0);
    const vint candidate = (x >= 3) & (x < u.width - 2) & (out->h.valid == 0) &
                           (out->maxgrad >= LSD_MIN_USE_GRAD);
    if (!VANY(candidate)) return; /* no hole to fill in this block */
    vint vsum = (vint)0;
    vfloat sum_d = (vfloat)0.0f;
    vfloat sum_w = (vfloat)0.0f;
    for (int dy = -2; dy <= 2; ++dy) {
        const int base = map_window_at(row + dy, x0);
        UNROLL_LOOP(5)
        for (int dx = -2; dx <= 2; ++dx) {
            const vint m = VLOAD(st->valid + base + dx) != 0;
            vsum += VSEL((vint)0, VLOAD(st->validity + base + dx), m);
            sum_d = VSEL(sum_d, sum_d + VLOAD(st->wd + base + dx), m);
            sum_w = VSEL(sum_w, sum_w + VLOAD(st->wi_ + base + dx), m);
        }
    }
    const vint fill = candidate & (((out->h.blacklisted >= LSD_MIN_BLACKLIST) &
                                    (vsum > LSD_VAL_SUM_MIN_FOR_CREATE)) |
                                   (vsum > LSD_VAL_SUM_MIN_FOR_UNBLACKLIST));
    out->h.valid = VSEL(out->h.valid, (vint)1, fill);
    out->h.blacklisted = VSEL(out->h.blacklisted, (vint)0, fill);
    out->h.validity = VSEL(out->h.validity, (vint)0, fill);
    out->h.opcode = VSEL(out->h.opcode, out->h.opcode | MAP_OP_FILLED, fill);
    out->h.next_stereo = VSEL(out->h.next_stereo, (vfloat)0.0f, fill);
    out->h.idepth = VSEL(out->h.idepth, map_unzero_v(sum_d / sum_w), fill);
    out->h.var = VSEL(out->h.var, (vfloat)LSD_VAR_RANDOM_INIT_INITIAL, fill);
    out->h.sidepth = VSEL(out->h.sidepth, (vfloat)-1.0f, fill);
    out->h.svar = VSEL(out->h.svar, (vfloat)-1.0f, fill);
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_fill(const map_update u, __global const int *restrict bands
                           CH_IN(ch_integrate_to_fill, map_px)
                           CH_OUT(ch_fill_to_regularize, map_px))
{
    MAP_WINDOW_STAGE(map_fill, 1, ch_integrate_to_fill, ch_fill_to_regularize,
                     CH_READ(ch_integrate_to_fill, p), CH_WRITE(ch_fill_to_regularize, q));
}
#endif
