/* kernels/mapping/pack.cl -- mapping stage 3.12: pack and output, the pipeline's sink.
 *
 * Per pixel of the band's own rows [o0, o1) (window depth 3):
 *   records_out[i]  the hypothesis narrowed to map_record: valid = (valid != 0), blacklisted
 *                   clamped to -128..127, validity and opcode clamped to 0..255, floats as they are
 *   depth_idepth[i], depth_var[i]   the tracking depth (setDepth, facts 8.9): (sidepth, svar)
 *                   where valid && sidepth >= -0.05, else (-1, -1)
 *   heat[i]         += 1 where steps > 0 (the pixel was scanned in this update)
 * per output row y (written once the row is complete):
 *   fstats[y * MAP_FSTATS + k]  floats: [0] sidepth over the row's valid pixels and [1] the written
 *                   tracking idepth over its DEPTH_SET pixels (a skipped pixel adds +0.0f), each
 *                   summed in float32 by a banked accumulator: bank k (0..15) adds the pixels
 *                   x = k, k + 16, ... in order, then the 16 banks are added in order from +0.0f
 *                   (the same for every MAP_UNROLL; a bank's adds do not wait on the others')
 * and per compute unit c (written once, at the end):
 *   stats[c * MAP_STATS + k]    ints: [0, 20) pixels per outcome (opcode & 31; 20..31 are not
 *                   counted), FILLED / REG_REMOVED / OCCLUDED flag counts, VALID, DEPTH_SET,
 *                   MAP_STAT_STEPS + clamp(steps, 0, MAP_MAX_STEPS) the histogram of scan steps
 * Integer counts are exact; the float sums have a fixed order per row, so a reference that adds the
 * same values in the same order agrees bit for bit, and no output depends on the bands.
 *
 * Channels  : ch_regularize_to_pack (map_px) in: rows [o0, o1), blocks of MAP_UNROLL pixels,
 *             row-major
 * Memory out: records_out, depth_idepth, depth_var, heat (W*H each, only the band's rows are
 *             touched), stats (MAP_CU * MAP_STATS), fstats (height * MAP_FSTATS, the band's rows)
 * Arguments : u (map_update: width, height), bands, records_out, depth_idepth, depth_var,
 *             stats, fstats, heat
 * Parameters: MAP_UNROLL, MAP_CU
 * Functions : map_pack_clear(&acc) once; map_pack_block(px, i0, x0, records_out, depth_idepth,
 *             depth_var, heat, &acc) per block, i0 = y * width + x0, x0 its first lane's x,
 *             blocks in row-major order; map_pack_row(&acc, y, fstats) after the last block
 *             of row y; map_pack_finish(&acc, stats) at the end (the fused kernel calls these; acc
 *             is private).
 * Reference : host/reference/mapping/pack.py. Launcher: host/mapping/pack.py.
 */
#include "mapping/channels.h"
#include "mapping/common.h"

/* banks of the per-row float sums (a multiple of every MAP_UNROLL) */
#define MAP_PACK_BANKS 16

/* the tracking depth's validity threshold on the smoothed inverse depth (facts 8.9) */
#define MAP_PACK_MIN_SIDEPTH (-0.05f)

typedef struct {
    vint count[MAP_STATS]; /* per-lane partial counts, combined at the end */
    float bank_valid[MAP_PACK_BANKS]; /* this row's banked float sums (MAP_FSTAT_*) */
    float bank_set[MAP_PACK_BANKS];
} map_pack_acc;

static inline void map_pack_clear(map_pack_acc *acc)
{
    for (int k = 0; k < MAP_STATS; ++k) acc->count[k] = (vint)0;
    for (int k = 0; k < MAP_PACK_BANKS; ++k) acc->bank_valid[k] = acc->bank_set[k] = 0.0f;
}

/* Pack block p at pixel index i0 (the first lane's y * width + x0): memory outputs and sums. */
static inline void map_pack_block(const map_px p, const size_t i0, const int x0,
                                  __global map_record *restrict records_out,
                                  __global float *restrict depth_idepth,
                                  __global float *restrict depth_var,
                                  __global int *restrict heat, map_pack_acc *acc)
{
    const vint valid = p.h.valid != 0;
    const vint depth_set = valid & (p.h.sidepth >= MAP_PACK_MIN_SIDEPTH);
    const vint scanned = p.steps > 0;
#if MAP_UNROLL == 16 /* 64-byte aligned blocks of the output streams */
    VSTREAM16(VSEL((vfloat)-1.0f, p.h.sidepth, depth_set), (__global float16 *)(depth_idepth + i0));
    VSTREAM16(VSEL((vfloat)-1.0f, p.h.svar, depth_set), (__global float16 *)(depth_var + i0));
#else
    VSTORE(VSEL((vfloat)-1.0f, p.h.sidepth, depth_set), depth_idepth + i0);
    VSTORE(VSEL((vfloat)-1.0f, p.h.svar, depth_set), depth_var + i0);
#endif
    if (VANY(scanned)) VSTORE(VLOAD(heat + i0) + VMASK01(scanned), heat + i0);

    /* records */
    const vint f_valid = VMASK01(valid);
    const vint f_bl = VCLAMP(p.h.blacklisted, -128, 127);
    const vint f_validity = VCLAMP(p.h.validity, 0, 255);
    const vint f_op = VCLAMP(p.h.opcode, 0, 255);
#if MAP_UNROLL == 16 && defined(__ENDIAN_LITTLE__)
    /* the mirror of map_unpack_block: the six field vectors interleaved into the 96 words of the
     * 16 records by register shuffles, written as six 16-word vectors (streaming stores: the
     * records are read back only by the next update) */
    uint16 f[6];
    f[0] = as_uint16(f_valid | ((f_bl & 0xff) << 8) | (f_validity << 16) | (f_op << 24));
    f[1] = as_uint16(p.h.next_stereo);
    f[2] = as_uint16(p.h.idepth);
    f[3] = as_uint16(p.h.var);
    f[4] = as_uint16(p.h.sidepth);
    f[5] = as_uint16(p.h.svar);
    __global uint *words = (__global uint *)(records_out + i0);
#define MAP_PACK_IX(j, k, fa)                                                                    \
    ((16 * (k) + (j)) % 6 == (fa) ? (16 * (k) + (j)) / 6                                         \
                                  : ((16 * (k) + (j)) % 6 == (fa) + 1 ? 16 + (16 * (k) + (j)) / 6 : -1))
#define MAP_PACK_MERGE_AB(j, k, q) \
    ((16 * (k) + (j)) % 6 < 2 ? (j) : ((16 * (k) + (j)) % 6 < 4 ? 16 + (j) : -1))
#define MAP_PACK_MERGE_C(j, k, q) ((16 * (k) + (j)) % 6 < 4 ? (j) : 16 + (j))
#define MAP_PACK_WORDS(k)                                                                        \
    VSTREAM16(                                                                                   \
            VSHUFFLE2_16(VSHUFFLE2_16(VSHUFFLE2_16(f[0], f[1], LSD_LANES16(MAP_PACK_IX, k, 0)),  \
                                      VSHUFFLE2_16(f[2], f[3], LSD_LANES16(MAP_PACK_IX, k, 2)),  \
                                      LSD_LANES16(MAP_PACK_MERGE_AB, k, 0)),                     \
                         VSHUFFLE2_16(f[4], f[5], LSD_LANES16(MAP_PACK_IX, k, 4)),               \
                         LSD_LANES16(MAP_PACK_MERGE_C, k, 0)),                                   \
            (__global uint16 *)(words + 16 * (k)))
    MAP_PACK_WORDS(0);
    MAP_PACK_WORDS(1);
    MAP_PACK_WORDS(2);
    MAP_PACK_WORDS(3);
    MAP_PACK_WORDS(4);
    MAP_PACK_WORDS(5);
#elif MAP_UNROLL == 8 && defined(__ENDIAN_LITTLE__)
    /* the same with 8 lanes: the six fields as three 16-word pairs, interleaved into the 48
     * words of the 8 records by two register shuffles per 16 words, written as three 16-word
     * vectors (the lane loop below, writing the records field by field, was about 5 % of the
     * fused kernel on AMD Zen 3 by perf; this form: -3 % per update) */
    const uint16 fa = (uint16)(as_uint8(f_valid | ((f_bl & 0xff) << 8) | (f_validity << 16) |
                                        (f_op << 24)),
                               as_uint8(p.h.next_stereo));
    const uint16 fb = (uint16)(as_uint8(p.h.idepth), as_uint8(p.h.var));
    const uint16 fc = (uint16)(as_uint8(p.h.sidepth), as_uint8(p.h.svar));
    __global uint *words = (__global uint *)(records_out + i0);
/* word w = 16 k + j of the block is field w % 6 of lane w / 6; field f of lane l is lane
 * 8 (f % 2) + l of fa (f < 2), fb (f < 4) or fc */
#define MAP_PACK8_W(j, k) (16 * (k) + (j))
#define MAP_PACK8_AB(j, k, q)                                                                    \
    (MAP_PACK8_W(j, k) % 6 < 2 ? 8 * (MAP_PACK8_W(j, k) % 6) + MAP_PACK8_W(j, k) / 6             \
     : (MAP_PACK8_W(j, k) % 6 < 4 ? 16 + 8 * (MAP_PACK8_W(j, k) % 6 - 2) + MAP_PACK8_W(j, k) / 6 \
                                  : -1))
#define MAP_PACK8_C(j, k, q)                                                                     \
    (MAP_PACK8_W(j, k) % 6 < 4 ? (j) : 16 + 8 * (MAP_PACK8_W(j, k) % 6 - 4) + MAP_PACK8_W(j, k) / 6)
#define MAP_PACK8_WORDS(k)                                                                       \
    VSTOREN(16, VSHUFFLE2_16(VSHUFFLE2_16(fa, fb, LSD_LANES16(MAP_PACK8_AB, k, 0)), fc,          \
                             LSD_LANES16(MAP_PACK8_C, k, 0)),                                    \
            words + 16 * (k))
    MAP_PACK8_WORDS(0);
    MAP_PACK8_WORDS(1);
    MAP_PACK8_WORDS(2);
#else
    /* one lane at a time */
    int valid_l[LSD_VEC], bl_l[LSD_VEC], validity_l[LSD_VEC], op_l[LSD_VEC];
    float next_l[LSD_VEC], id_l[LSD_VEC], var_l[LSD_VEC], sid_l[LSD_VEC], svar_l[LSD_VEC];
    VSTORE(f_valid, valid_l);
    VSTORE(f_bl, bl_l);
    VSTORE(f_validity, validity_l);
    VSTORE(f_op, op_l);
    VSTORE(p.h.next_stereo, next_l);
    VSTORE(p.h.idepth, id_l);
    VSTORE(p.h.var, var_l);
    VSTORE(p.h.sidepth, sid_l);
    VSTORE(p.h.svar, svar_l);
    for (int l = 0; l < LSD_VEC; ++l) {
        map_record r;
        r.valid = (uchar)valid_l[l];
        r.blacklisted = (char)bl_l[l];
        r.validity = (uchar)validity_l[l];
        r.opcode = (uchar)op_l[l];
        r.next_stereo = next_l[l];
        r.idepth = id_l[l];
        r.var = var_l[l];
        r.sidepth = sid_l[l];
        r.svar = svar_l[l];
        records_out[i0 + l] = r;
    }
#endif

    /* counts: one compare per bin, all lanes at once */
    const vint outcome = p.h.opcode & MAP_OP_OUTCOME_MASK;
    int first[LSD_VEC];
    VSTORE(outcome, first);
    if (!VANY(outcome != first[0]) && first[0] < MAP_OP_OUTCOMES) {
        acc->count[MAP_STAT_OUTCOME + first[0]] += (vint)1; /* one outcome for the whole block */
    } else {
        UNROLL_LOOP(MAP_OP_OUTCOMES)
        for (int k = 0; k < MAP_OP_OUTCOMES; ++k)
            acc->count[MAP_STAT_OUTCOME + k] += VMASK01(outcome == k);
    }
    if (VANY((p.h.opcode & (MAP_OP_FILLED | MAP_OP_REG_REMOVED | MAP_OP_OCCLUDED)) != 0)) {
        acc->count[MAP_STAT_FILLED] += VMASK01((p.h.opcode & MAP_OP_FILLED) != 0);
        acc->count[MAP_STAT_REG_REMOVED] += VMASK01((p.h.opcode & MAP_OP_REG_REMOVED) != 0);
        acc->count[MAP_STAT_OCCLUDED] += VMASK01((p.h.opcode & MAP_OP_OCCLUDED) != 0);
    }
    acc->count[MAP_STAT_VALID] += VMASK01(valid);
    acc->count[MAP_STAT_DEPTH_SET] += VMASK01(depth_set);
    if (VANY(scanned)) { /* most blocks scan nothing: every lane in bin 0 */
        const vint steps = VCLAMP(p.steps, 0, MAP_MAX_STEPS);
        UNROLL_LOOP(MAP_MAX_STEPS + 1)
        for (int k = 0; k <= MAP_MAX_STEPS; ++k) acc->count[MAP_STAT_STEPS + k] += VMASK01(steps == k);
    } else {
        acc->count[MAP_STAT_STEPS] += (vint)1;
    }

    /* float sums: lane l of the block goes to bank (x0 + l) % 16 */
    const int b = x0 % MAP_PACK_BANKS; /* x0 is a multiple of MAP_UNROLL, which divides 16 */
    VSTORE(VLOAD(acc->bank_valid + b) + VSEL((vfloat)0.0f, p.h.sidepth, valid), acc->bank_valid + b);
    VSTORE(VLOAD(acc->bank_set + b) + VSEL((vfloat)0.0f, p.h.sidepth, depth_set), acc->bank_set + b);
}

/* Row y is complete: write its sums (the banks added in order), start the next row's. */
static inline void map_pack_row(map_pack_acc *acc, const int y, __global float *restrict fstats)
{
    float sum_valid = 0.0f;
    float sum_set = 0.0f;
    for (int k = 0; k < MAP_PACK_BANKS; ++k) {
        sum_valid += acc->bank_valid[k];
        sum_set += acc->bank_set[k];
        acc->bank_valid[k] = acc->bank_set[k] = 0.0f;
    }
    fstats[(size_t)y * MAP_FSTATS + MAP_FSTAT_SIDEPTH_VALID] = sum_valid;
    fstats[(size_t)y * MAP_FSTATS + MAP_FSTAT_SIDEPTH_SET] = sum_set;
}

/* Write this compute unit's statistics (lanes combined in order; integer sums are exact). */
static inline void map_pack_finish(const map_pack_acc *acc, __global int *restrict stats)
{
    for (int k = 0; k < MAP_STATS; ++k) {
        int lanes[LSD_VEC];
        VSTORE(acc->count[k], lanes);
        int total = 0;
        for (int l = 0; l < LSD_VEC; ++l) total += lanes[l];
        stats[(size_t)LSD_CU_ID * MAP_STATS + k] = total;
    }
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_pack(const map_update u, __global const int *restrict bands,
                           __global map_record *restrict records_out,
                           __global float *restrict depth_idepth,
                           __global float *restrict depth_var, __global int *restrict stats,
                           __global float *restrict fstats, __global int *restrict heat
                           CH_IN(ch_regularize_to_pack, map_px))
{
    CH_OPEN(ch_regularize_to_pack);
    int r0, r1;
    map_rows(bands, 3, u.height, &r0, &r1);
    const int nbx = u.width / MAP_UNROLL;
    map_pack_acc acc;
    map_pack_clear(&acc);
    for (int r = r0; r < r1; ++r) {
        PIPELINE_LOOP
        for (int bx = 0; bx < nbx; ++bx) {
            map_px p;
            CH_READ(ch_regularize_to_pack, p);
            map_pack_block(p, (size_t)r * u.width + (size_t)(bx * MAP_UNROLL), bx * MAP_UNROLL,
                           records_out, depth_idepth, depth_var, heat, &acc);
        }
        map_pack_row(&acc, r, fstats);
    }
    map_pack_finish(&acc, stats);
    CH_CLOSE_READ(ch_regularize_to_pack);
}
#endif
