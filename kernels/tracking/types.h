/* kernels/tracking/types.h -- the elements that flow through the tracking channels.
 *
 * Every element is a BLOCK of TRACK_UNROLL keypoints, one per vector lane (structure of
 * vectors; kernels/common/vector.h). Mirrored in host/tracking/types.py (a test checks the
 * sizes). Coordinates in pixels of the current pyramid level or in the (scaled) metric units of
 * the camera frames; intensities 0..255. Flags and validity are 0/1 ints per lane.
 */
#ifndef LSD_TRACKING_TYPES_H
#define LSD_TRACKING_TYPES_H

#include "tracking/params.h"
#include "common/types.h"
#include "common/vector.h"

/* Frame cache pixel: Q8.8 fixed point (value * 256) or float. */
#if TRACK_FIXED_POINT
#define TRACK_PIXEL_T ushort
#else
#define TRACK_PIXEL_T float
#endif
typedef TRACK_PIXEL_T track_pixel;
typedef VTYPEN(TRACK_PIXEL_T, 4) track_pixel4;
typedef VTYPE(TRACK_PIXEL_T) vpixel; /* one pixel per lane */

/* ch_read_to_project: keypoint position in the keyframe camera frame. idepth = 1/z, and
 * idepth == 0 marks a padding lane (it flows through and is skipped like an invalid point). */
typedef struct {
    vfloat x, y, z, idepth;
} track_point;

/* ch_read_to_residual: keyframe intensity, inverse-depth variance and inverse depth. */
typedef struct {
    vfloat intensity, var, idepth;
} track_attr;

/* ch_project_to_interp: projected position (the safe address (2, 2) when invalid) and the
 * in-bounds flag that travels with the point. */
typedef struct {
    vfloat u, v;
    vint valid;
} track_uv;

/* ch_project_to_residual: the point in the current camera frame (x = y = 0, z = 1 when
 * invalid) and its usage term min(1, z_keyframe / z_frame) (0 when invalid). */
typedef struct {
    vfloat x, y, z, usage;
} track_warped;

/* ch_interp_to_residual: interpolated intensity and half-central-difference gradients of the
 * current frame at the projected position, with the in-bounds flag. */
typedef struct {
    vfloat intensity, gx, gy;
    vint valid;
} track_sample;

/* ch_residual_to_accumulate: everything the linear-system unit needs. gx, gy are scaled by the
 * focal lengths; w is the final (Huber x variance) weight. iref, inew: the keyframe intensity
 * (before the affine brightness model) and the frame's interpolated intensity, for the sums of
 * the brightness fit. flags: bit 0 in bounds, bit 1 good. An invalid lane carries zeros (z = 1)
 * and flags 0. */
typedef struct {
    vfloat x, y, z, gx, gy, r, w, usage, iref, inew;
    vint flags;
} track_term;

#define TRACK_FLAG_IN_BOUNDS 1
#define TRACK_FLAG_GOOD 2

#endif /* LSD_TRACKING_TYPES_H */
