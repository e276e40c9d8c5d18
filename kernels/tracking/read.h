/* kernels/tracking/read.h -- the body of tracking stage read.cl:
 * keypoint read: split one block of stored keypoints into the two streams.
 *
 * Shared by the tracking pipeline (kernels/tracking/read.cl, fused.cl) and the Sim(3)
 * alignment pipeline (kernels/sim3/), whose stages wrap it with their own channels. It needs only
 * the element types and the vector layer: the includer's params header sets TRACK_UNROLL,
 * TRACK_FIXED_POINT and TRACK_GATHER (kernels/sim3/params.h maps its SIM3_* values onto them).
 * The formulas and the layout are documented in kernels/tracking/read.cl.
 */
#ifndef LSD_TRACKING_READ_H
#define LSD_TRACKING_READ_H

#include "common/channels.h"
#include "tracking/types.h"

static inline void track_read_block(__global const float *restrict xyzd,
                                    __global const float *restrict iv, track_point *p,
                                    track_attr *a)
{
    p->x = VLOAD(xyzd);
    p->y = VLOAD(xyzd + TRACK_UNROLL);
    p->z = VLOAD(xyzd + 2 * TRACK_UNROLL);
    p->idepth = VLOAD(xyzd + 3 * TRACK_UNROLL);
    a->intensity = VLOAD(iv);
    a->var = VLOAD(iv + TRACK_UNROLL);
    a->idepth = p->idepth;
}

#endif /* LSD_TRACKING_READ_H */
