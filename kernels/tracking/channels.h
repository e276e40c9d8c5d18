/* kernels/tracking/channels.h -- the channels of the tracking pipeline (thesis Fig. 4.2).
 *
 *   kp_xyzd, kp_iv -> track_read --ch_read_to_project-----> track_project
 *                          |                                  |       |
 *                          |            ch_project_to_interp -+       +- ch_project_to_residual
 *                          |                                  v                |
 *                          |                            track_interp           |
 *                          |                                  | ch_interp_to_residual
 *                          +--ch_read_to_residual----------> track_residual <--+
 *                                                             | ch_residual_to_accumulate
 *                                                             v
 *                                                    track_accumulate -> result, flags
 *
 * Every stage file includes this header, so each one is a complete translation unit for every
 * backend. Depths matter only on hardware: the bypass channels (read -> residual,
 * project -> residual) must cover the latency of the stages they skip. In emulation every FIFO
 * holds a whole stream. host/tracking/pipeline.py declares the same graph (CHANNELS) and a test
 * checks the two against each other.
 */
#ifndef LSD_TRACKING_CHANNELS_H
#define LSD_TRACKING_CHANNELS_H

#include "tracking/params.h"
#include "common/channels.h"
#include "tracking/types.h"

CHANNEL(ch_read_to_project, track_point, 64)
CHANNEL(ch_read_to_residual, track_attr, 512)
CHANNEL(ch_project_to_interp, track_uv, 64)
CHANNEL(ch_project_to_residual, track_warped, 256)
CHANNEL(ch_interp_to_residual, track_sample, 64)
CHANNEL(ch_residual_to_accumulate, track_term, 64)

#endif /* LSD_TRACKING_CHANNELS_H */
