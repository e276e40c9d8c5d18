/* kernels/mapping/lpu.cl -- mapping fast part 4: the loop processing unit (LSD-SLAM's scan loop).
 *
 * For each job the stage collects the job's ceil((n + 4) / MAP_FAST_UNROLL) sample groups into a
 * private array s[0 .. n + 3] (padding lanes land past s[n + 3] and are never used), then for
 * every step i = 0 .. n - 1, with e_m = s[i + m] - k[m] (m = 0..4, k[4] = K_+2):
 *   E_i = e4*e4 + e3*e3 + e2*e2 + e1*e1 + e0*e0            (left to right, this order)
 *   C_i = e4*e4' + e3*e3' + e2*e2' + e1*e1' + e0*e0'       (i >= 1; e' the errors of step i - 1)
 * computed MAP_FAST_UNROLL steps at a time (lane-wise: each lane is the scalar sum). The
 * bookkeeping is LSD-SLAM's sequential loop: best = second = +inf, i_best = i_second = -1;
 * E_i < best: the best becomes the second, E_i the best; else E_i < second: E_i the second.
 * Then err_pre = E[i_best - 1], diff_pre = C[i_best] (both -1 when i_best == 0), err_post =
 * E[i_best + 1], diff_post = C[i_best + 1] (both -1 when i_best == n - 1), and the best position
 * (bx, by) = (px + (float)i_best * sx, py + (float)i_best * sy). A tie goes to the earlier step.
 * If no E_i is a number (NaN samples), i_best stays -1 (err_best = +inf, pre and post -1): the
 * depth stage rejects it as not found.
 *
 * Channels  : ch_generate_to_lpu (map_job)     in,  the jobs, then the end job (n <= 0)
 *             ch_subpixel_to_lpu (map_samples) in,  the groups of every job, then the end group
 *             ch_lpu_to_depth    (map_match)   out, one match per job (no end marker)
 * Arguments : u (map_update: width, height), bands (bound the loop, as in generate.cl)
 * Parameters: MAP_FAST_UNROLL, MAP_CU
 *
 * A job with n > MAP_MAX_STEPS breaks the stream contract (the epipolar stage reports -4
 * instead); the LPU still consumes its groups but keeps only what fits and scans
 * MAP_MAX_STEPS steps, so it never writes outside its arrays.
 *
 * Functions for a fused kernel: map_lpu_groups(n), map_lpu_store(s, g, samples) (group g into
 * s[MAP_LPU_BUF]), map_lpu_scan(job, s, &match).
 */
#include "mapping/channels.h"
#include "mapping/common.h"

/* steps rounded up to whole lane groups, and the sample buffer: every group of a job of at most
 * MAP_MAX_STEPS steps, and the 4 + MAP_FU samples past the last step group that the lane-wise
 * error loads touch */
#define MAP_LPU_STEPS (((MAP_MAX_STEPS + MAP_FU - 1) / MAP_FU) * MAP_FU)
#define MAP_LPU_BUF (MAP_LPU_STEPS + 4 + MAP_FU)

/* Sample groups of a job of n steps. */
static inline int map_lpu_groups(const int n)
{
    return (n + 4 + MAP_FU - 1) / MAP_FU;
}

/* Group g of a job's samples into s[g * MAP_FU ..] (a group that does not fit is dropped). */
static inline void map_lpu_store(float *s, const int g, const map_samples smp)
{
    if ((g + 1) * MAP_FU <= MAP_LPU_BUF) VSTOREN(MAP_FU, smp.value, s + g * MAP_FU);
}

/* The scan of one job over its samples s[0 .. n + 3] (s holds MAP_LPU_BUF floats).
 *
 * With MAP_FU >= 8 the sequential best / second-best loop is replaced by two reductions that give
 * the same answer: each step's key is (bits of E_i) << 32 | i, which orders like (E_i, i) because
 * E_i >= 0 (a sum of squares; steps whose E_i is NaN or +inf never win in the loop and get the
 * largest key). The loop's best is the smallest key; its second is the smallest key of the other
 * steps (for j < i_best it holds the earlier minimum, for j > i_best anything strictly smaller
 * replaces it, so it is the minimum of the others, ties to the earlier step). Keys are kept as
 * lane-wise smallest and second smallest over the step groups, so the second is the minimum over
 * the lanes with the best's lane replaced by its second. */
static inline void map_lpu_scan(const map_job job, const float *s, map_match *m)
{
    const int n = min(job.n, MAP_MAX_STEPS);
    float E[MAP_LPU_STEPS];
    float C[MAP_LPU_STEPS + 1]; /* C[i] for step i >= 1 */
#if MAP_FU >= 8
    typedef VTYPEN(ulong, MAP_FU) fvulong;
    fvulong k1 = (fvulong)ULONG_MAX; /* lane-wise smallest key */
    fvulong k2 = (fvulong)ULONG_MAX; /* lane-wise second smallest */
#endif
    for (int i0 = 0; i0 < n; i0 += MAP_FU) {
        /* a_m: e_m of steps i0 .. i0 + FU - 1; b_m: e_m of the steps one later */
#if MAP_FU >= 8
        /* the two whole groups that hold samples i0 .. i0 + 2 FU - 1, slid in registers */
        const fvfloat lo = VLOADN(MAP_FU, s + i0);
        const fvfloat hi = VLOADN(MAP_FU, s + i0 + MAP_FU);
        const fvfloat s1 = VSLIDEN(MAP_FU, lo, hi, 1);
        const fvfloat s2 = VSLIDEN(MAP_FU, lo, hi, 2);
        const fvfloat s3 = VSLIDEN(MAP_FU, lo, hi, 3);
        const fvfloat s4 = VSLIDEN(MAP_FU, lo, hi, 4);
        const fvfloat s5 = VSLIDEN(MAP_FU, lo, hi, 5);
        const fvfloat a0 = lo - job.k[0];
        const fvfloat a1 = s1 - job.k[1];
        const fvfloat a2 = s2 - job.k[2];
        const fvfloat a3 = s3 - job.k[3];
        const fvfloat a4 = s4 - job.k[4];
        const fvfloat b0 = s1 - job.k[0];
        const fvfloat b1 = s2 - job.k[1];
        const fvfloat b2 = s3 - job.k[2];
        const fvfloat b3 = s4 - job.k[3];
        const fvfloat b4 = s5 - job.k[4];
#else
        const fvfloat a0 = VLOADN(MAP_FU, s + i0) - job.k[0];
        const fvfloat a1 = VLOADN(MAP_FU, s + i0 + 1) - job.k[1];
        const fvfloat a2 = VLOADN(MAP_FU, s + i0 + 2) - job.k[2];
        const fvfloat a3 = VLOADN(MAP_FU, s + i0 + 3) - job.k[3];
        const fvfloat a4 = VLOADN(MAP_FU, s + i0 + 4) - job.k[4];
        const fvfloat b0 = VLOADN(MAP_FU, s + i0 + 1) - job.k[0];
        const fvfloat b1 = VLOADN(MAP_FU, s + i0 + 2) - job.k[1];
        const fvfloat b2 = VLOADN(MAP_FU, s + i0 + 3) - job.k[2];
        const fvfloat b3 = VLOADN(MAP_FU, s + i0 + 4) - job.k[3];
        const fvfloat b4 = VLOADN(MAP_FU, s + i0 + 5) - job.k[4];
#endif
        const fvfloat e = a4 * a4 + a3 * a3 + a2 * a2 + a1 * a1 + a0 * a0;
        VSTOREN(MAP_FU, e, E + i0);
        VSTOREN(MAP_FU, b4 * a4 + b3 * a3 + b2 * a2 + b1 * a1 + b0 * a0, C + i0 + 1);
#if MAP_FU >= 8
        const fvint idx = (fvint)i0 + VIOTAN(MAP_FU);
        const fvulong key =
            (VCONVERTN(ulong, MAP_FU, LSD_CAT(as_uint, MAP_FU)(e)) << 32) |
            VCONVERTN(ulong, MAP_FU, LSD_CAT(as_uint, MAP_FU)(idx));
        const fvulong k = VSEL((fvulong)ULONG_MAX, key,
                               VCONVERTN(long, MAP_FU, (idx < n) & (e < INFINITY)));
        if (i0 == 0) { /* the first group: k1 is all ULONG_MAX, k2 stays so */
            k1 = k;
        } else {
            const fvulong hi_k = VSEL(k1, k, k > k1); /* max(k1, k) */
            k2 = VSEL(k2, hi_k, hi_k < k2);
            k1 = VSEL(k1, k, k < k1);
        }
#endif
    }
#if MAP_FU >= 8
    const ulong kb = VHMIN_ULONGN(MAP_FU, k1);
    const int i_best = kb == ULONG_MAX ? -1 : (int)(uint)kb;
    const float best = kb == ULONG_MAX ? INFINITY : as_float((uint)(kb >> 32));
    const fvulong others = VSEL(k1, k2, VCONVERTN(long, MAP_FU, VIOTAN(MAP_FU) == (fvint)(i_best & (MAP_FU - 1))));
    const ulong ks = VHMIN_ULONGN(MAP_FU, others);
    const int i_second = ks == ULONG_MAX ? -1 : (int)(uint)ks;
    const float second = ks == ULONG_MAX ? INFINITY : as_float((uint)(ks >> 32));
#else
    float best = INFINITY;
    float second = INFINITY;
    int i_best = -1;
    int i_second = -1;
    for (int i = 0; i < n; ++i) { /* branch-free: the comparisons are data-dependent */
        const float e = E[i];
        const int new_best = e < best;
        const int new_second = !new_best && e < second;
        second = new_best ? best : (new_second ? e : second);
        i_second = new_best ? i_best : (new_second ? i : i_second);
        best = new_best ? e : best;
        i_best = new_best ? i : i_best;
    }
#endif
    const int has_pre = i_best >= 1;
    const int has_post = i_best >= 0 && i_best < n - 1;
    m->err_best = best;
    m->err_second = second;
    m->err_pre = has_pre ? E[i_best - 1] : -1.0f;
    m->err_post = has_post ? E[i_best + 1] : -1.0f;
    m->diff_pre = has_pre ? C[i_best] : -1.0f;
    m->diff_post = has_post ? C[i_best + 1] : -1.0f;
    m->bx = job.px + (float)i_best * job.sx;
    m->by = job.py + (float)i_best * job.sy;
    m->i_best = i_best;
    m->i_second = i_second;
    m->n = job.n;
    m->pad = 0;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_lpu(const map_update u, __global const int *restrict bands
                          CH_IN(ch_generate_to_lpu, map_job)
                          CH_IN(ch_subpixel_to_lpu, map_samples)
                          CH_OUT(ch_lpu_to_depth, map_match))
{
    int r0, r1;
    map_rows(bands, 1, u.height, &r0, &r1);
    const int limit = (r1 - r0) * u.width + 1; /* at most one job per pixel, and the end job */
    CH_OPEN(ch_generate_to_lpu);
    CH_OPEN(ch_subpixel_to_lpu);
    CH_OPEN(ch_lpu_to_depth);
    float s[MAP_LPU_BUF];
    for (int i = 0; i < MAP_LPU_BUF; ++i) s[i] = 0.0f;
    PIPELINE_LOOP
    for (int it = 0; it < limit; ++it) {
        map_job job;
        CH_READ(ch_generate_to_lpu, job);
        if (job.n <= 0) break;
        const int groups = map_lpu_groups(job.n);
        for (int g = 0; g < groups; ++g) {
            map_samples smp;
            CH_READ(ch_subpixel_to_lpu, smp);
            map_lpu_store(s, g, smp);
        }
        map_match m;
        map_lpu_scan(job, s, &m);
        CH_WRITE(ch_lpu_to_depth, m);
    }
    map_samples end;
    CH_READ(ch_subpixel_to_lpu, end);
    CH_CLOSE_READ(ch_generate_to_lpu);
    CH_CLOSE_READ(ch_subpixel_to_lpu);
    CH_CLOSE_WRITE(ch_lpu_to_depth);
}
#endif
