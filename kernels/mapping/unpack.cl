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
