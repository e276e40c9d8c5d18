/* kernels/tracking/project.h -- the body of tracking stage project.cl:
 * projection of one block of keypoints with a pose (R may carry a scale: Sim(3)).
 *
 * Shared by the tracking pipeline (kernels/tracking/project.cl, fused.cl) and the Sim(3)
 * alignment pipeline (kernels/sim3/), whose stages wrap it with their own channels. It needs only
 * the element types and the vector layer: the includer's params header sets TRACK_UNROLL,
 * TRACK_FIXED_POINT and TRACK_GATHER (kernels/sim3/params.h maps its SIM3_* values onto them).
 * The formulas and the layout are documented in kernels/tracking/project.cl.
 */
#ifndef LSD_TRACKING_PROJECT_H
#define LSD_TRACKING_PROJECT_H

#include "common/channels.h"
#include "tracking/types.h"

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

#endif /* LSD_TRACKING_PROJECT_H */
