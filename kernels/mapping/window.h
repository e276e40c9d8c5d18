/* kernels/mapping/window.h -- what the two 5x5 window stages on map_px blocks share: fill holes
 * (fill.cl) and regularise (regularize.cl), alone as stage kernels or inside fused.cl.
 *
 * Row rings in __local memory (design section 1):
 *   window fields   a ring of MAP_WINDOW_ROWS (5) rows, slot row % 5, with MAP_WINDOW_PAD (2)
 *                   padding cells each side, pixel x of a row at map_window_at(row, x); the lanes
 *                   of a block read the window at offsets -2..+2 straight from these rows (VLOAD
 *                   at x0 + dx), so the padding cells hold defined values (map_window_pad_cell);
 *   pending fields  the fields a stage only passes through, for the rows still to be emitted: a
 *                   ring of MAP_WINDOW_PENDING_ROWS (3) rows, pixel x at map_window_pending_at(row,
 *                   x) (when row r is pushed, rows r - 2 .. r await emission), in a
 *                   map_window_pending member of the stage's state.
 *
 * The driver: a stage reads the rows [a, b) = map_rows(bands, DEPTH) of its band and emits the
 * rows [a', b') = map_rows(bands, DEPTH + 1); after the last block of input row r has been pushed,
 * the rows map_window_due gives (common.h) are emitted, every block in order. MAP_WINDOW_DUE_ROWS
 * is that loop over the rows due (fused.cl nests three of them); MAP_WINDOW_STAGE is a whole stage
 * kernel's body around the stage's NAME_init / NAME_push / NAME_emit functions.
 */
#ifndef LSD_MAPPING_WINDOW_H
#define LSD_MAPPING_WINDOW_H

#include "mapping/common.h"

#define MAP_WINDOW_PAD 2
#define MAP_WINDOW_STRIDE (MAP_MAX_WIDTH + 2 * MAP_WINDOW_PAD)
#define MAP_WINDOW_ROWS 5
#define MAP_WINDOW_PENDING_ROWS 3
/* padding cells of a window ring: MAP_WINDOW_PAD each side of each of its rows */
#define MAP_WINDOW_PAD_CELLS (MAP_WINDOW_ROWS * 2 * MAP_WINDOW_PAD)

/* Index of pixel x of `row` in a window field (a ring of MAP_WINDOW_ROWS * MAP_WINDOW_STRIDE). */
static inline int map_window_at(const int row, const int x)
{
    return (row % MAP_WINDOW_ROWS) * MAP_WINDOW_STRIDE + MAP_WINDOW_PAD + x;
}

/* Index of pixel x of `row` in a pending field (a ring of MAP_WINDOW_PENDING_ROWS rows). */
static inline int map_window_pending_at(const int row, const int x)
{
    return (row % MAP_WINDOW_PENDING_ROWS) * MAP_MAX_WIDTH + x;
}

/* Index of padding cell k (0 <= k < MAP_WINDOW_PAD_CELLS) of a window field for rows of
 * `width` pixels: per ring slot the MAP_WINDOW_PAD cells left of x = 0, then those right of
 * x = width - 1. */
static inline int map_window_pad_cell(const int k, const int width)
{
    const int slot = k / (2 * MAP_WINDOW_PAD);
    const int p = k % (2 * MAP_WINDOW_PAD);
    return slot * MAP_WINDOW_STRIDE + (p < MAP_WINDOW_PAD ? p : width + p);
}

/* The map_px fields a window stage passes through unchanged, for the rows awaiting emission. */
typedef struct {
    int blacklisted[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
    int opcode[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
    int steps[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
    float next_stereo[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
    float sidepth[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
    float svar[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
    float maxgrad[MAP_WINDOW_PENDING_ROWS * MAP_MAX_WIDTH];
} map_window_pending;

/* Keep the pass-through fields of block p at pending index ci (map_window_pending_at). */
static inline void map_window_keep(MAP_ROWS map_window_pending *pd, const int ci, const map_px p)
{
    VSTORE(p.h.blacklisted, pd->blacklisted + ci);
    VSTORE(p.h.opcode, pd->opcode + ci);
    VSTORE(p.steps, pd->steps + ci);
    VSTORE(p.h.next_stereo, pd->next_stereo + ci);
    VSTORE(p.h.sidepth, pd->sidepth + ci);
    VSTORE(p.h.svar, pd->svar + ci);
    VSTORE(p.maxgrad, pd->maxgrad + ci);
}

/* Put the pass-through fields kept at pending index ci into *out. */
static inline void map_window_restore(MAP_ROWS const map_window_pending *pd, const int ci,
                                      map_px *out)
{
    out->h.blacklisted = VLOAD(pd->blacklisted + ci);
    out->h.opcode = VLOAD(pd->opcode + ci);
    out->steps = VLOAD(pd->steps + ci);
    out->h.next_stereo = VLOAD(pd->next_stereo + ci);
    out->h.sidepth = VLOAD(pd->sidepth + ci);
    out->h.svar = VLOAD(pd->svar + ci);
    out->maxgrad = VLOAD(pd->maxgrad + ci);
}

/* `MAP_WINDOW_DUE_ROWS(e, r, r1, height, e0, e1) { ... }`: the block runs for every output row e
 * (in order) that a window stage with input rows [.., r1) and output rows [e0, e1) emits once
 * input row r is complete (map_window_due). Declares e_first and e_last in the enclosing block. */
#define MAP_WINDOW_DUE_ROWS(e, r, r1, height, e0, e1)                                          \
    int e##_first, e##_last;                                                                   \
    map_window_due((r), (r1), (height), (e0), (e1), &e##_first, &e##_last);                    \
    for (int e = e##_first; e <= e##_last; ++e)

/* The body of a window stage kernel on map_px blocks (it needs the kernel arguments u and
 * bands): a __local NAME_state st, the stage's functions NAME_init(&st, u), NAME_push(&st, row,
 * bx, p) and NAME_emit(&st, row, bx, u, &q); input channel IN at window depth DEPTH, output
 * channel OUT at DEPTH + 1. READ_P and WRITE_Q are the kernel's channel operations, spelled out
 * where the kernel calls the macro: READ_P reads input block bx of row r into map_px p, WRITE_Q
 * writes the emitted block q of row e. A width above MAP_MAX_WIDTH reads and writes nothing
 * (the host's channel check reports it). */
#define MAP_WINDOW_STAGE(NAME, DEPTH, IN, OUT, READ_P, WRITE_Q)                                \
    MAP_ROWS_STATE(NAME##_state, st);                                                          \
    CH_OPEN(IN);                                                                               \
    CH_OPEN(OUT);                                                                              \
    int r0, r1, e0, e1;                                                                        \
    map_rows(bands, (DEPTH), u.height, &r0, &r1);                                              \
    map_rows(bands, (DEPTH) + 1, u.height, &e0, &e1);                                          \
    const int nbx = u.width / MAP_UNROLL;                                                      \
    if (u.width <= MAP_MAX_WIDTH) {                                                            \
        NAME##_init(MAP_ROWS_REF(st), u);                                                      \
        for (int r = r0; r < r1; ++r) {                                                        \
            PIPELINE_LOOP                                                                      \
            for (int bx = 0; bx < nbx; ++bx) {                                                 \
                map_px p;                                                                      \
                READ_P;                                                                        \
                NAME##_push(MAP_ROWS_REF(st), r, bx, p);                                       \
            }                                                                                  \
            MAP_WINDOW_DUE_ROWS(e, r, r1, u.height, e0, e1) {                                  \
                PIPELINE_LOOP                                                                  \
                for (int bx = 0; bx < nbx; ++bx) {                                             \
                    map_px q;                                                                  \
                    NAME##_emit(MAP_ROWS_REF(st), e, bx, u, &q);                               \
                    WRITE_Q;                                                                   \
                }                                                                              \
            }                                                                                  \
        }                                                                                      \
    }                                                                                          \
    CH_CLOSE_READ(IN);                                                                         \
    CH_CLOSE_WRITE(OUT)

#endif /* LSD_MAPPING_WINDOW_H */
