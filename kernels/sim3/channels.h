/* kernels/sim3/channels.h -- the channels of the Sim(3) keyframe-to-keyframe alignment pipeline.
 *
 *   kp_xyzd, kp_iv, kp_grad -> sim3_read --ch_read_to_project--> sim3_project
 *                                  |                              |    |    |
 *                                  |       ch_project_to_interp --+    |    +-- ch_project_to_residual
 *                                  |                              v    |                 |
 *                                  |                      sim3_interp  | ch_project_to_depth
 *                                  |                              |    v                 |
 *                                  |                              |  sim3_depth <- tgt_idepth, tgt_var
 *                                  |      ch_interp_to_residual   |    | ch_depth_to_residual
 *                                  +--ch_read_to_residual-----> sim3_residual <----------+
 *                                                                 | ch_residual_to_accumulate
 *                                                                 v
 *                                                       sim3_accumulate -> result, flags
 *
 * Every stage file includes this header, so each one is a complete translation unit for every
 * backend. The bypass channels (read -> residual, project -> residual) must cover the latency of
 * the stages they skip on hardware; in emulation every FIFO holds a whole stream.
 * host/sim3/pipeline.py declares the same graph (CHANNELS) and a test checks the two.
 */
#ifndef LSD_SIM3_CHANNELS_H
#define LSD_SIM3_CHANNELS_H

#include "sim3/params.h"
#include "common/channels.h"
#include "sim3/types.h"

CHANNEL(ch_read_to_project, track_point, 64)
CHANNEL(ch_read_to_residual, sim3_attr, 512)
CHANNEL(ch_project_to_interp, track_uv, 64)
CHANNEL(ch_project_to_depth, track_uv, 64)
CHANNEL(ch_project_to_residual, track_warped, 256)
CHANNEL(ch_interp_to_residual, track_sample, 64)
CHANNEL(ch_depth_to_residual, sim3_target, 64)
CHANNEL(ch_residual_to_accumulate, sim3_term, 64)

#endif /* LSD_SIM3_CHANNELS_H */
