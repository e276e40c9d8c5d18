/* kernels/mapping/unpack.cl -- mapping stage 3.1: input memory controller and unpack unit.
 *
 * Streams the keyframe's pixel records (the 192-bit map_record: valid, blacklisted, validity,
 * op-code, nextStereoFrameMinID, idepth, var, sidepth, svar) and the keyframe image, widened to
 * the per-lane hypothesis map_hyp (8-bit fields -> int, blacklisted sign-extended) plus the
 * keyframe intensity of each pixel. Nothing is decided here; every pixel of the rows is sent.
 *
 * Memory in : records[y * width + x]   map_record, row-major, width * height
 *             kf_image[y * width + x]  float 0..255, the keyframe's level-0 image
 * Channels  : ch_unpack_to_check (map_unpacked) out: rows [r0, r1) of window depth 0 of this
 *             compute unit (map_rows(bands, 0, ...)), row-major, one block per MAP_UNROLL
 *             pixels (lane l = pixel x = bx * MAP_UNROLL + l), (r1 - r0) * width / MAP_UNROLL
 *             blocks per compute unit.
 * Arguments : u (map_update: width, height), bands (2 ints per compute unit: o0, o1),
 *             records, kf_image
 * Parameters: MAP_UNROLL, MAP_CU
 */
#include "mapping/channels.h"
#include "mapping/common.h"

#if MAP_UNROLL == 16 && defined(__ENDIAN_LITTLE__)
/* 16 records are 96 32-bit words, read as six 16-word vectors w0..w5 (the thesis's wide memory
 * words); word f of record l is word 6 l + f. Field f of the 16 lanes is sliced out by register
 * shuffles: of each pair (w0, w1), (w2, w3), (w4, w5) the lanes whose word lies in it, then the
 * three merged. No per-record scalar loads, no array round trip. */
#define MAP_UNPACK_IX(l, f, base) \
    ((6 * (l) + (f)) >= (base) && (6 * (l) + (f)) < (base) + 32 ? 6 * (l) + (f) - (base) : -1)
#define MAP_UNPACK_MERGE_AB(l, f, q) \
    (6 * (l) + (f) < 32 ? (l) : (6 * (l) + (f) < 64 ? 16 + (l) : -1))
#define MAP_UNPACK_MERGE_C(l, f, q) (6 * (l) + (f) < 64 ? (l) : 16 + (l))
#define MAP_UNPACK_FIELD(w, f)                                                                   \
    VSHUFFLE2_16(VSHUFFLE2_16(VSHUFFLE2_16(w[0], w[1], LSD_LANES16(MAP_UNPACK_IX, f, 0)),        \
                              VSHUFFLE2_16(w[2], w[3], LSD_LANES16(MAP_UNPACK_IX, f, 32)),       \
                              LSD_LANES16(MAP_UNPACK_MERGE_AB, f, 0)),                           \
                 VSHUFFLE2_16(w[4], w[5], LSD_LANES16(MAP_UNPACK_IX, f, 64)),                    \
                 LSD_LANES16(MAP_UNPACK_MERGE_C, f, 0))

static inline void map_unpack_block(__global const map_record *restrict rec,
                                    __global const float *restrict img, map_unpacked *out)
{
    __global const uint *words = (__global const uint *)rec;
    uint16 w[6];
    for (int k = 0; k < 6; ++k) w[k] = VLOADN(16, words + 16 * k);
    const int16 head = as_int16(MAP_UNPACK_FIELD(w, 0)); /* valid, blacklisted, validity, opcode */
    out->h.valid = head & 0xff;
    out->h.blacklisted = (head << 16) >> 24; /* byte 1, sign-extended (char) */
    out->h.validity = (head >> 16) & 0xff;
    out->h.opcode = (head >> 24) & 0xff;
    out->h.next_stereo = as_float16(MAP_UNPACK_FIELD(w, 1));
    out->h.idepth = as_float16(MAP_UNPACK_FIELD(w, 2));
    out->h.var = as_float16(MAP_UNPACK_FIELD(w, 3));
    out->h.sidepth = as_float16(MAP_UNPACK_FIELD(w, 4));
    out->h.svar = as_float16(MAP_UNPACK_FIELD(w, 5));
    out->intensity = VLOAD(img);
}
#elif defined(__ENDIAN_LITTLE__)
/* Fewer lanes: each field as a vector literal of its lanes' words (word 6 l + f of the block),
 * which the compiler reads as whole vectors and shuffles; no private arrays (a lane loop that
 * fills them and the vector reloads fail store-to-load forwarding: measured on AMD Zen 3 with
 * MAP_UNROLL 8, one of the hottest spots of the fused kernel). */
#define MAP_UNPACK_FIELD(f) VGATHERN(LSD_VEC, uint, words + (f), VIOTA * 6)
#define MAP_UNPACK_AS(t, x) LSD_CAT(LSD_CAT(as_, t), LSD_VSUF(LSD_VEC))(x)
static inline void map_unpack_block(__global const map_record *restrict rec,
                                    __global const float *restrict img, map_unpacked *out)
{
    __global const uint *words = (__global const uint *)rec;
    const vint head = MAP_UNPACK_AS(int, MAP_UNPACK_FIELD(0)); /* valid, blacklisted, .. */
    out->h.valid = head & 0xff;
    out->h.blacklisted = (head << 16) >> 24; /* byte 1, sign-extended (char) */
    out->h.validity = (head >> 16) & 0xff;
    out->h.opcode = (head >> 24) & 0xff;
    out->h.next_stereo = MAP_UNPACK_AS(float, MAP_UNPACK_FIELD(1));
    out->h.idepth = MAP_UNPACK_AS(float, MAP_UNPACK_FIELD(2));
    out->h.var = MAP_UNPACK_AS(float, MAP_UNPACK_FIELD(3));
    out->h.sidepth = MAP_UNPACK_AS(float, MAP_UNPACK_FIELD(4));
    out->h.svar = MAP_UNPACK_AS(float, MAP_UNPACK_FIELD(5));
    out->intensity = VLOAD(img);
}
#else
/* One block: the MAP_UNROLL records and intensities starting at rec / img. */
static inline void map_unpack_block(__global const map_record *restrict rec,
                                    __global const float *restrict img, map_unpacked *out)
{
    int valid[LSD_VEC], blacklisted[LSD_VEC], validity[LSD_VEC], opcode[LSD_VEC];
    float next_stereo[LSD_VEC], idepth[LSD_VEC], var[LSD_VEC], sidepth[LSD_VEC], svar[LSD_VEC];
    VLANE_LOOP(l) {
        const map_record r = rec[l];
        valid[l] = (int)r.valid;
        blacklisted[l] = (int)r.blacklisted;
        validity[l] = (int)r.validity;
        opcode[l] = (int)r.opcode;
        next_stereo[l] = r.next_stereo;
        idepth[l] = r.idepth;
        var[l] = r.var;
        sidepth[l] = r.sidepth;
        svar[l] = r.svar;
    }
    out->h.valid = VLOAD(valid);
    out->h.blacklisted = VLOAD(blacklisted);
    out->h.validity = VLOAD(validity);
    out->h.opcode = VLOAD(opcode);
    out->h.next_stereo = VLOAD(next_stereo);
    out->h.idepth = VLOAD(idepth);
    out->h.var = VLOAD(var);
    out->h.sidepth = VLOAD(sidepth);
    out->h.svar = VLOAD(svar);
    out->intensity = VLOAD(img);
}
#endif

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_unpack(const map_update u, __global const int *restrict bands,
                             __global const map_record *restrict records,
                             __global const float *restrict kf_image
                             CH_OUT(ch_unpack_to_check, map_unpacked))
{
    CH_OPEN(ch_unpack_to_check);
    int r0, r1;
    map_rows(bands, 0, u.height, &r0, &r1);
    const int nbx = u.width / MAP_UNROLL;
    for (int r = r0; r < r1; ++r) {
        PIPELINE_LOOP
        for (int bx = 0; bx < nbx; ++bx) {
            const size_t i = (size_t)r * (size_t)u.width + (size_t)(bx * MAP_UNROLL);
            map_unpacked b;
            map_unpack_block(records + i, kf_image + i, &b);
            CH_WRITE(ch_unpack_to_check, b);
        }
    }
    CH_CLOSE_WRITE(ch_unpack_to_check);
}
#endif
