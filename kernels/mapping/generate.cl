/* kernels/mapping/generate.cl -- mapping fast part 1: the sample positions of every scan.
 *
 * For each job (one keypoint's epipolar scan, map_job) the stage forwards the job unchanged to
 * the loop processing unit and emits the scan's n + 4 reference-frame sample positions in groups
 * of MAP_FAST_UNROLL lanes; a new job always starts a new group:
 *   sample j (0 <= j < n + 4) at (px + (float)(j - 2) * sx, py + (float)(j - 2) * sy), valid 1
 *   (computed from the index, never accumulated, so lane j is the same number on every width);
 *   padding lanes of a job's last group at (px, py), valid 0 (in bounds: fetched, then ignored).
 * Step i (0 <= i < n) of the scan compares samples i .. i + 4 with the keyframe samples.
 *
 * Channels  : ch_epipolar_to_generate (map_job)    in,  the jobs of the band in pixel order, then
 *                                                  the end job (n == 0; n <= 0 ends the stream)
 *             ch_generate_to_fetch    (map_points) out, ceil((n + 4) / MAP_FAST_UNROLL) groups per
 *                                                  job, then the end group: valid -1 in every lane,
 *                                                  positions (8, 8)
 *             ch_generate_to_lpu      (map_job)    out, every job unchanged, then the end job
 *                                                  (all fields 0)
 * Arguments : u (map_update: width, height), bands (2 ints per compute unit). They only bound the
 *             loop: a band has at most one job per pixel at depth 1, so a stream that lacks its end
 *             job stops there (and the host reports the unread or missing elements) instead of
 *             spinning in emulation.
 * Parameters: MAP_FAST_UNROLL (lanes per group), MAP_CU
 *
 * Functions for a fused kernel: map_generate_groups(n), map_generate_positions(job, g, &points),
 * map_generate_end(&points), map_generate_end_job(&job).
 */
#include "mapping/channels.h"
#include "mapping/common.h"

/* Groups of MAP_FAST_UNROLL samples that a job of n steps occupies. */
static inline int map_generate_groups(const int n)
{
    return (n + 4 + MAP_FU - 1) / MAP_FU;
}

/* Group g (0 <= g < map_generate_groups(job.n)) of the job's sample positions. */
static inline void map_generate_positions(const map_job job, const int g, map_points *pts)
{
    const int samples = job.n + 4;
    const fvint j = (fvint)(g * MAP_FU) + VIOTAN(MAP_FU); /* sample index of each lane */
    const fvfloat t = VCONVERTN(float, MAP_FU, j - 2);
    const fvint v = VSEL((fvint)0, (fvint)1, j < samples);
    const fvint pad = v == 0;
    pts->x = VSEL(job.px + t * job.sx, (fvfloat)job.px, pad);
    pts->y = VSEL(job.py + t * job.sy, (fvfloat)job.py, pad);
    pts->valid = v;
}

/* The group that ends the sample stream: every lane valid -1, at the in-bounds position (8, 8). */
static inline void map_generate_end(map_points *pts)
{
    pts->x = (fvfloat)8.0f;
    pts->y = (fvfloat)8.0f;
    pts->valid = (fvint)(-1);
}

/* The job that ends a job stream: all fields 0 (n == 0). */
static inline void map_generate_end_job(map_job *job)
{
    job->px = 0.0f;
    job->py = 0.0f;
    job->sx = 0.0f;
    job->sy = 0.0f;
    for (int m = 0; m < 5; ++m) job->k[m] = 0.0f;
    job->n = 0;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_generate(const map_update u, __global const int *restrict bands
                               CH_IN(ch_epipolar_to_generate, map_job)
                               CH_OUT(ch_generate_to_fetch, map_points)
                               CH_OUT(ch_generate_to_lpu, map_job))
{
    int r0, r1;
    map_rows(bands, 1, u.height, &r0, &r1);
    /* one iteration per group: at most one job per pixel, each of at most this many groups */
    const int limit = (r1 - r0) * u.width * map_generate_groups(MAP_MAX_STEPS) + 1;
    CH_OPEN(ch_epipolar_to_generate);
    CH_OPEN(ch_generate_to_fetch);
    CH_OPEN(ch_generate_to_lpu);
    map_job job;
    int g = 0;
    int groups = 0;
    PIPELINE_LOOP
    for (int it = 0; it < limit; ++it) {
        if (g == groups) { /* the current job is done: take the next one */
            CH_READ(ch_epipolar_to_generate, job);
            if (job.n <= 0) break;
            CH_WRITE(ch_generate_to_lpu, job);
            groups = map_generate_groups(job.n);
            g = 0;
        }
        map_points pts;
        map_generate_positions(job, g, &pts);
        CH_WRITE(ch_generate_to_fetch, pts);
        ++g;
    }
    map_points end;
    map_job end_job;
    map_generate_end(&end);
    map_generate_end_job(&end_job);
    CH_WRITE(ch_generate_to_fetch, end);
    CH_WRITE(ch_generate_to_lpu, end_job);
    CH_CLOSE_READ(ch_epipolar_to_generate);
    CH_CLOSE_WRITE(ch_generate_to_fetch);
    CH_CLOSE_WRITE(ch_generate_to_lpu);
}
#endif
