/* kernels/mapping/fused.cl -- the fused mapping variant: the same twelve stage functions composed
 * in one single-work-item kernel per compute unit, blocks passed in registers and the three 5x5
 * windows' row buffers side by side in local memory, instead of channels.
 *
 * Same inputs and outputs as the dataflow pipeline (kernels/mapping/pipeline.cl), bit-identical to
 * it. Per input row of the band: unpack and push every block into the keypoint check's window;
 * for each check row that becomes due, run epipolar, the fast part (generate, fetch, subpixel,
 * LPU) for every scanned lane, depth, integrate, and push into the fill window; for each fill
 * row that becomes due, push into the regularise window; for each regularise row due, pack.
 *
 * Arguments : u, bands, records, kf_image, tracking_flags, kf_cache, ref_cache, records_out,
 *             depth_idepth, depth_var, stats, fstats, heat (as the stage kernels)
 * Parameters: every MAP_* parameter
 */
#define LSD_FUNCTIONS_ONLY
#include "mapping/unpack.cl"
#include "mapping/check.cl"
#include "mapping/epipolar.cl"
#include "mapping/generate.cl"
#include "mapping/fetch.cl"
#include "mapping/subpixel.cl"
#include "mapping/lpu.cl"
#include "mapping/depth.cl"
#include "mapping/integrate.cl"
#include "mapping/fill.cl"
#include "mapping/regularize.cl"
#include "mapping/pack.cl"

/* the fast part for one job, in registers: generate -> fetch -> subpixel -> LPU */
static inline void map_fused_scan(const map_job job, __global const map_cache_t *restrict ref_cache,
                                  const int width, float *s, map_match *m)
{
    const int groups = map_generate_groups(job.n);
    for (int g = 0; g < groups; ++g) {
        map_points pts;
        map_window win;
        map_samples smp;
        map_generate_positions(job, g, &pts);
        map_fetch_group(ref_cache, width, pts, &win);
        map_subpixel_group(win, &smp);
        map_lpu_store(s, g, smp);
    }
    map_lpu_scan(job, s, m);
}

STAGE_KERNEL void map_fused(const map_update u, __global const int *restrict bands,
                            __global const map_record *restrict records,
                            __global const float *restrict kf_image,
                            __global const uchar *restrict tracking_flags,
                            __global const map_cache_t *restrict kf_cache,
                            __global const map_cache_t *restrict ref_cache,
                            __global map_record *restrict records_out,
                            __global float *restrict depth_idepth,
                            __global float *restrict depth_var, __global int *restrict stats,
                            __global float *restrict fstats, __global int *restrict heat)
{
    MAP_ROWS_STATE(map_check_state, check_st);
    MAP_ROWS_STATE(map_fill_state, fill_st);
    MAP_ROWS_STATE(map_reg_state, reg_st);
    int r0, r1, c0, c1, f0, f1, g0, g1;
    map_rows(bands, 0, u.height, &r0, &r1);
    map_rows(bands, 1, u.height, &c0, &c1);
    map_rows(bands, 2, u.height, &f0, &f1);
    map_rows(bands, 3, u.height, &g0, &g1);
    const int nbx = u.width / MAP_UNROLL;
    const float inc_base = map_integrate_inc_base(u);
    map_match none;
    none.err_best = none.err_second = none.err_pre = none.err_post = 0.0f;
    none.diff_pre = none.diff_post = none.bx = none.by = 0.0f;
    none.i_best = none.i_second = none.n = none.pad = 0;
    float s[MAP_LPU_BUF];
    for (int i = 0; i < MAP_LPU_BUF; ++i) s[i] = 0.0f;
    map_pack_acc acc;
    map_pack_clear(&acc);
    if (u.width > MAP_MAX_WIDTH) return;
    map_check_init(MAP_ROWS_REF(check_st), u);
    map_fill_init(MAP_ROWS_REF(fill_st), u);
    map_reg_init(MAP_ROWS_REF(reg_st), u);

    for (int r = r0; r < r1; ++r) {
        PIPELINE_LOOP
        for (int bx = 0; bx < nbx; ++bx) {
            const size_t i = (size_t)r * (size_t)u.width + (size_t)(bx * MAP_UNROLL);
            map_unpacked b;
            map_unpack_block(records + i, kf_image + i, &b);
            map_check_push(MAP_ROWS_REF(check_st), r, bx, b);
        }
        MAP_WINDOW_DUE_ROWS(e, r, r1, u.height, c0, c1) {
            PIPELINE_LOOP
            for (int bx = 0; bx < nbx; ++bx) {
                map_checked c;
                map_epl ep;
                map_job_lanes jobs;
                map_match m[LSD_VEC];
                map_obs o;
                map_px p;
                map_check_emit(MAP_ROWS_REF(check_st), e, bx, u, tracking_flags, &c);
                map_epipolar_block(c, e, bx, u, kf_cache, &ep, &jobs);
                int codes[LSD_VEC];
                VSTORE(ep.code, codes);
                VLANE_LOOP(l) {
                    if (codes[l] == MAP_CODE_SCAN) map_fused_scan(map_job_of(&jobs, l), ref_cache, u.width, s, &m[l]);
                    else m[l] = none;
                }
                map_depth_block(ep, m, bx * MAP_UNROLL, e, u, &o);
                map_integrate_block(o, u, inc_base, &p);
                map_fill_push(MAP_ROWS_REF(fill_st), e, bx, p);
            }
            MAP_WINDOW_DUE_ROWS(f, e, c1, u.height, f0, f1) {
                PIPELINE_LOOP
                for (int bx = 0; bx < nbx; ++bx) {
                    map_px q;
                    map_fill_emit(MAP_ROWS_REF(fill_st), f, bx, u, &q);
                    map_reg_push(MAP_ROWS_REF(reg_st), f, bx, q);
                }
                MAP_WINDOW_DUE_ROWS(g, f, f1, u.height, g0, g1) {
                    PIPELINE_LOOP
                    for (int bx = 0; bx < nbx; ++bx) {
                        map_px z;
                        map_reg_emit(MAP_ROWS_REF(reg_st), g, bx, u, &z);
                        map_pack_block(z, (size_t)g * u.width + (size_t)(bx * MAP_UNROLL),
                                       bx * MAP_UNROLL, records_out, depth_idepth, depth_var,
                                       heat, &acc);
                    }
                    map_pack_row(&acc, g, fstats);
                }
            }
        }
    }
    map_pack_finish(&acc, stats);
}
