/* kernels/mapping/regularize.cl -- mapping stage 3.11: regularise (facts 8.2), a 5x5 window stage.
 *
 * For a pixel c with 2 <= x < w - 2, 2 <= y < h - 2 that is valid in the input:
 * sum = val_sum = sum_ivar = 0 (floats), n_occ = n_not = 0, and over the valid pixels s of its
 * 5x5 window (c included), dx = -2..2 OUTER, dy = -2..2 INNER:
 *   diff = s.idepth - c.idepth; if diff*diff > s.var + c.var: an outlier, counted in n_occ when
 *   s.idepth > c.idepth, and skipped; else val_sum += (float)s.validity; n_not++;
 *   ivar = 1 / (s.var + (float)(dx*dx + dy*dy) * REG_DIST_VAR); sum += s.idepth * ivar;
 *   sum_ivar += ivar.
 * Then: val_sum < 24: valid = 0, blacklisted -= 1, opcode |= OP_REG_REMOVED; else if
 * u.remove_occlusions && n_occ > n_not: valid = 0, opcode |= OP_OCCLUDED; else
 * sidepth = UNZERO(sum / sum_ivar), svar = 1 / sum_ivar (idepth and var unchanged).
 * Every other pixel leaves unchanged, and so does every pixel when !u.regularize (the window
 * latency and row bookkeeping stay the same). All reads see the input (pre-regularise) values;
 * window cells outside the image never matter (the regularised range keeps the window inside).
 *
 * Channels  : ch_fill_to_regularize (map_px) in: rows [a, b) at window depth 2;
 *             ch_regularize_to_pack (map_px) out: rows [a', b') at depth 3 (the band's own
 *             rows: a' = a + 2 unless a == 0, b' = b - 2 unless b == h); blocks of MAP_UNROLL
 *             pixels, row-major. Output row r - 2 is emitted after the last block of input row
 *             r; after the last input row of the image's bottom band rows h - 2, h - 1 follow.
 * Arguments : u (map_update: regularize, remove_occlusions, width, height; width <=
 *             MAP_MAX_WIDTH, else the kernel reads nothing and the host's channel check reports
 *             it), bands (2 ints per compute unit)
 * Parameters: MAP_UNROLL, MAP_CU, MAP_MAX_WIDTH (row-buffer length)
 *
 * Function API (the fused kernel calls these; the state lives in __local memory):
 *   __local map_reg_state st;                      one per compute unit (kernel scope)
 *   map_reg_init(&st, u)                           once, before the first push
 *   map_reg_push(&st, row, bx, px)                 every input block, in stream order
 *   MAP_WINDOW_DUE_ROWS(e, r, r1, height, e0, e1)  after input row r is complete: the rows due
 *   map_reg_emit(&st, row, bx, u, &out)            every block of each row due, bx in order
 * Row buffers and the kernel's driver loop as in fill.cl (kernels/mapping/window.h): window
 * fields in the ring of 5 rows, the other fields (the centre's own, valid and validity included)
 * in the ring of 3 rows. The window
 * holds idepth, var, validity as a float where the pixel is valid and NaN where it is not (one
 * load gives both the mask and the value the sum adds), and 1 / (var + d2 REG_DIST_VAR) for the
 * window's six squared distances d2, the same values the loop would compute, with 6 divisions
 * per pixel instead of 25.
 *
 * Reference : host/reference/mapping/regularize.py. Launcher: host/mapping/regularize.py.
 */
#include "mapping/channels.h"
#include "mapping/window.h"

typedef struct {
    /* window fields, ring of MAP_WINDOW_ROWS rows: [map_window_at(row, x)] */
    float wvalidity[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE]; /* (float)validity, NaN: not valid */
    float idepth[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float var[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    /* 1 / (var + d2 REG_DIST_VAR) for the window's six squared distances d2 = 0, 1, 2, 4, 5, 8,
     * computed once per pixel when it is pushed instead of at each of its 25 uses (same value) */
    float ivar0[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float ivar1[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float ivar2[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float ivar4[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float ivar5[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    float ivar8[MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE];
    /* the other fields of the rows awaiting emission: [map_window_pending_at(row, x)] */
    int valid[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
    int validity[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
    map_window_pending pending;
} map_reg_state;
MAP_ROWS_DECLARE(map_reg_state)

/* Mark the padding cells of every window row invalid (only lanes whose result is discarded
 * read them, but their values are then defined). */
static inline void map_reg_init(MAP_ROWS map_reg_state *st, const map_update u)
{
    for (int k = 0; k < MAP_WINDOW_PAD_CELLS; ++k) {
        const int i = map_window_pad_cell(k, u.width);
        st->wvalidity[i] = NAN;
        st->idepth[i] = 0.0f;
        st->var[i] = 1.0f;
        st->ivar0[i] = 1.0f / (1.0f + 0.0f * LSD_REG_DIST_VAR);
        st->ivar1[i] = 1.0f / (1.0f + 1.0f * LSD_REG_DIST_VAR);
        st->ivar2[i] = 1.0f / (1.0f + 2.0f * LSD_REG_DIST_VAR);
        st->ivar4[i] = 1.0f / (1.0f + 4.0f * LSD_REG_DIST_VAR);
        st->ivar5[i] = 1.0f / (1.0f + 5.0f * LSD_REG_DIST_VAR);
        st->ivar8[i] = 1.0f / (1.0f + 8.0f * LSD_REG_DIST_VAR);
    }
}

/* Store input block bx of row `row`. */
static inline void map_reg_push(MAP_ROWS map_reg_state *st, const int row, const int bx,
                                const map_px p)
{
    const int x0 = bx * MAP_UNROLL;
    const int wi = map_window_at(row, x0);
    const int ci = map_window_pending_at(row, x0);
    VSTORE(VSEL((vfloat)NAN, VCONVERT(float, p.h.validity), p.h.valid != 0), st->wvalidity + wi);
    VSTORE(p.h.valid, st->valid + ci);
    VSTORE(p.h.validity, st->validity + ci);
    VSTORE(p.h.idepth, st->idepth + wi);
    VSTORE(p.h.var, st->var + wi);
    if (VANY(p.h.valid != 0)) { /* the window only ever uses the weights of valid pixels */
        VSTORE(1.0f / (p.h.var + 0.0f * LSD_REG_DIST_VAR), st->ivar0 + wi);
        VSTORE(1.0f / (p.h.var + 1.0f * LSD_REG_DIST_VAR), st->ivar1 + wi);
        VSTORE(1.0f / (p.h.var + 2.0f * LSD_REG_DIST_VAR), st->ivar2 + wi);
        VSTORE(1.0f / (p.h.var + 4.0f * LSD_REG_DIST_VAR), st->ivar4 + wi);
        VSTORE(1.0f / (p.h.var + 5.0f * LSD_REG_DIST_VAR), st->ivar5 + wi);
        VSTORE(1.0f / (p.h.var + 8.0f * LSD_REG_DIST_VAR), st->ivar8 + wi);
    }
    map_window_keep(&st->pending, ci, p);
}

/* Output block bx of row `row` (its input rows row - 2 .. row + 2 must have been pushed when
 * the row is inside the regularised range). */
static inline void map_reg_emit(MAP_ROWS const map_reg_state *st, const int row, const int bx,
                                const map_update u, map_px *out)
{
    const int x0 = bx * MAP_UNROLL;
    const int wi = map_window_at(row, x0);
    const int ci = map_window_pending_at(row, x0);
    out->h.valid = VLOAD(st->valid + ci);
    out->h.validity = VLOAD(st->validity + ci);
    out->h.idepth = VLOAD(st->idepth + wi);
    out->h.var = VLOAD(st->var + wi);
    map_window_restore(&st->pending, ci, out);
    if (!u.regularize || row < 2 || row >= u.height - 2) return;

    const vint x = map_lane_x(x0);
    const vint centre = (x >= 2) & (x < u.width - 2) & (out->h.valid != 0);
    if (!VANY(centre)) return; /* no lane to regularise: all leave unchanged */
    int rows[5];
    for (int dy = -2; dy <= 2; ++dy)
        rows[dy + 2] = map_window_at(row + dy, x0);
    const vfloat c_idepth = out->h.idepth;
    const vfloat c_var = out->h.var;
    vfloat sum = (vfloat)0.0f;
    vfloat val_sum = (vfloat)0.0f;
    vfloat sum_ivar = (vfloat)0.0f;
    vint n_occ = (vint)0;
    vint n_not = (vint)0;
    UNROLL_LOOP(5)
    for (int dx = -2; dx <= 2; ++dx) {
        UNROLL_LOOP(5)
        for (int dy = -2; dy <= 2; ++dy) {
            const int i = rows[dy + 2] + dx;
            const vfloat s_validity = VLOAD(st->wvalidity + i);
            const vint m = s_validity == s_validity; /* valid: not NaN */
            const vfloat s_idepth = VLOAD(st->idepth + i);
            const vfloat s_var = VLOAD(st->var + i);
            const vfloat diff = s_idepth - c_idepth;
            const vint outlier = (diff * diff) > (s_var + c_var);
            const vint inlier = m & (outlier == 0);
            if (u.remove_occlusions) { /* the counts matter only for occlusion removal */
                n_occ += VMASK01(m & outlier & (s_idepth > c_idepth));
                n_not += VMASK01(inlier);
            }
            val_sum = VSEL(val_sum, val_sum + s_validity, inlier);
            /* 1 / (s.var + d2 REG_DIST_VAR), precomputed at push. An if-chain, not a pointer
             * select: PoCL 3.0 miscompiles selects between __local pointers (measured). */
            const int d2 = dx * dx + dy * dy;
            vfloat ivar;
            if (d2 == 0) ivar = VLOAD(st->ivar0 + i);
            else if (d2 == 1) ivar = VLOAD(st->ivar1 + i);
            else if (d2 == 2) ivar = VLOAD(st->ivar2 + i);
            else if (d2 == 4) ivar = VLOAD(st->ivar4 + i);
            else if (d2 == 5) ivar = VLOAD(st->ivar5 + i);
            else ivar = VLOAD(st->ivar8 + i);
            sum = VSEL(sum, sum + s_idepth * ivar, inlier);
            sum_ivar = VSEL(sum_ivar, sum_ivar + ivar, inlier);
        }
    }
    const vint removed = centre & (val_sum < (float)LSD_VAL_SUM_MIN_FOR_KEEP);
    const vint kept = centre & (removed == 0);
    const vint occluded = kept & (vint)(u.remove_occlusions ? -1 : 0) & (n_occ > n_not);
    const vint smoothed = kept & (occluded == 0);
    out->h.valid = VSEL(out->h.valid, (vint)0, removed | occluded);
    out->h.blacklisted = out->h.blacklisted - VMASK01(removed);
    out->h.opcode = out->h.opcode | VSEL((vint)0, (vint)MAP_OP_REG_REMOVED, removed) |
                    VSEL((vint)0, (vint)MAP_OP_OCCLUDED, occluded);
    out->h.sidepth = VSEL(out->h.sidepth, map_unzero_v(sum / sum_ivar), smoothed);
    out->h.svar = VSEL(out->h.svar, 1.0f / sum_ivar, smoothed);
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_regularize(const map_update u, __global const int *restrict bands
                                 CH_IN(ch_fill_to_regularize, map_px)
                                 CH_OUT(ch_regularize_to_pack, map_px))
{
    MAP_WINDOW_STAGE(map_reg, 2, ch_fill_to_regularize, ch_regularize_to_pack,
                     CH_READ(ch_fill_to_regularize, p), CH_WRITE(ch_regularize_to_pack, q));
}
#endif
