/* kernels/tracking/project.cl -- tracking stage 2: image-frame projection.
 *
 * p' = R p + t with the current estimate T (keyframe -> frame), u = fx (x'/z') + cx,
 * v = fy (y'/z') + cy. A lane is valid iff it is not padding and 1 < u < w-2, 1 < v < h-2
 * (facts 4.3; written so that NaN fails). An invalid lane keeps flowing with the safe address
 * (2, 2), so the frame-cache fetch never leaves the image, and with x = y = 0, z = 1, usage 0.
 *
 * Channels  : ch_read_to_project     (track_point)  in,  n_blk blocks per compute unit
 *             ch_project_to_interp   (track_uv)     out, n_blk blocks per compute unit
 *             ch_project_to_residual (track_warped) out, n_blk blocks per compute unit
 * Arguments : n_blk, T (lsd_pose, keyframe -> frame), cam (lsd_camera of the level)
 * Parameters: TRACK_UNROLL, TRACK_CU
 */
#include "tracking/channels.h"

static inline void track_project_block(const track_point p, const lsd_pose T, const lsd_camera cam,
                                       track_uv *uv, track_warped *w)
{
    const vfloat x = T.r00 * p.x + T.r01 * p.y + T.r02 * p.z + T.t0;
    const vfloat y = T.r10 * p.x + T.r11 * p.y + T.r12 * p.z + T.t1;
    const vfloat z = T.r20 * p.x + T.r21 * p.y + T.r22 * p.z + T.t2;
    const vfloat u = cam.fx * (x / z) + cam.cx;
    const vfloat v = cam.fy * (y / z) + cam.cy;
    const vint valid = (p.idepth != 0.0f) & (u > 1.0f) & (v > 1.0f) &
                       (u < (float)(cam.width - 2)) & (v < (float)(cam.height - 2));
    uv->u = VSEL((vfloat)2.0f, u, valid);
    uv->v = VSEL((vfloat)2.0f, v, valid);
    uv->valid = VMASK01(valid);
    w->x = VSEL((vfloat)0.0f, x, valid);
    w->y = VSEL((vfloat)0.0f, y, valid);
    w->z = VSEL((vfloat)1.0f, z, valid);
    w->usage = VSEL((vfloat)0.0f, VMINF((vfloat)1.0f, p.z / z), valid);
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void track_project(const uint n_blk, const lsd_pose T, const lsd_camera cam
                                CH_IN(ch_read_to_project, track_point)
                                CH_OUT(ch_project_to_interp, track_uv)
                                CH_OUT(ch_project_to_residual, track_warped))
{
    CH_OPEN(ch_read_to_project);
    CH_OPEN(ch_project_to_interp);
    CH_OPEN(ch_project_to_residual);
    PIPELINE_LOOP
    for (uint i = 0; i < n_blk; ++i) {
        track_point p;
        track_uv uv;
        track_warped w;
        CH_READ(ch_read_to_project, p);
        track_project_block(p, T, cam, &uv, &w);
        CH_WRITE(ch_project_to_interp, uv);
        CH_WRITE(ch_project_to_residual, w);
    }
    CH_CLOSE_READ(ch_read_to_project);
    CH_CLOSE_WRITE(ch_project_to_interp);
    CH_CLOSE_WRITE(ch_project_to_residual);
}
#endif
