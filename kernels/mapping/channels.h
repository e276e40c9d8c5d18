/* kernels/mapping/channels.h -- the channels of the mapping pipeline (thesis Fig. 5.2, 5.9).
 *
 *  records, keyframe image
 *      -> map_unpack --ch_unpack_to_check--> map_check --ch_check_to_epipolar--> map_epipolar
 *  map_epipolar --ch_epipolar_to_generate--> map_generate --ch_generate_to_fetch--> map_fetch
 *      --ch_fetch_to_subpixel--> map_subpixel --ch_subpixel_to_lpu--> map_lpu          (fast part)
 *  map_generate --ch_generate_to_lpu--> map_lpu --ch_lpu_to_depth--> map_depth
 *  map_epipolar --ch_epipolar_to_depth (bypass, all pixels)--> map_depth
 *  map_depth --ch_depth_to_integrate--> map_integrate --ch_integrate_to_fill--> map_fill
 *      --ch_fill_to_regularize--> map_regularize --ch_regularize_to_pack--> map_pack
 *      -> records, tracking depth, statistics
 *
 * The slow channels carry one block of MAP_UNROLL pixels per element, every pixel of the band;
 * the fast channels carry variable-length streams: one job per scanned keypoint (ended by a job
 * with n == 0), MAP_FAST_UNROLL samples per element (ended by an all -1 group), one match per job.
 * The bypass channel must be deep enough on hardware to cover the fast part's latency.
 * host/mapping/pipeline.py declares the same graph and a test checks the two against each other.
 */
#ifndef LSD_MAPPING_CHANNELS_H
#define LSD_MAPPING_CHANNELS_H

#include "mapping/params.h"
#include "common/channels.h"
#include "mapping/types.h"

CHANNEL(ch_unpack_to_check, map_unpacked, 64)
CHANNEL(ch_check_to_epipolar, map_checked, 64)
CHANNEL(ch_epipolar_to_generate, map_job, 256)
CHANNEL(ch_epipolar_to_depth, map_epl, 1024)
CHANNEL(ch_generate_to_fetch, map_points, 64)
CHANNEL(ch_generate_to_lpu, map_job, 64)
CHANNEL(ch_fetch_to_subpixel, map_window, 64)
CHANNEL(ch_subpixel_to_lpu, map_samples, 64)
CHANNEL(ch_lpu_to_depth, map_match, 256)
CHANNEL(ch_depth_to_integrate, map_obs, 64)
CHANNEL(ch_integrate_to_fill, map_px, 64)
CHANNEL(ch_fill_to_regularize, map_px, 64)
CHANNEL(ch_regularize_to_pack, map_px, 64)

#endif /* LSD_MAPPING_CHANNELS_H */
