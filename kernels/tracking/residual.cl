/* kernels/tracking/residual.cl -- tracking stage 4: residual, good test and weights.
 *
 * Per point (facts 4.3-4.4, T = keyframe -> frame with translation t, p' = (x, y, z)):
 *   r      = (a I_keyframe + b) - I_frame(u, v)             (affine brightness model, a, b below)
 *   good   = r^2 < 1600 + 0.25 (dx^2 + dy^2)            (frame half-differences at (u, v))
 *   Gx, Gy = fx dx, fy dy
 *   g0     = (t_x z - t_z x) / (z^2 d),  g1 = (t_y z - t_z y) / (z^2 d),  d = keyframe idepth
 *   w_p    = 1 / (16 + var (Gx g0 + Gy g1)^2)           (variance-normalised weight)
 *   e      = |r| sqrt(w_p),  w_h = 1 if e < 1.5 else 1.5 / e       (Huber)
 *   w      = w_h w_p
 * An out-of-bounds lane leaves as zeros (z = 1) with flags 0. The term also carries I_keyframe
 * (raw, before a, b) and I_frame(u, v) for the brightness fit's sums (accumulate.cl).
 *
 * Affine brightness (beyond LSD-SLAM; DSO's gain and offset of the frame against its keyframe,
 * docs/photometric.md): a = aff_a, b = aff_b are runtime arguments, so the host's LM loop can
 * re-fit them between passes without a rebuild. a = 1, b = 0 gives LSD-SLAM's residual bit for
 * bit (1 * x == x and x + 0 == x in float32, FP_CONTRACT OFF; intensities are never -0).
 *
 * Channels  : ch_read_to_residual       (track_attr)   in,  n_blk blocks per compute unit
 *             ch_project_to_residual    (track_warped) in,  n_blk blocks per compute unit
 *             ch_interp_to_residual     (track_sample) in,  n_blk blocks per compute unit
 *             ch_residual_to_accumulate (track_term)   out, n_blk blocks per compute unit
 * Arguments : n_blk, T (lsd_pose, keyframe -> frame), cam (lsd_camera of the level),
 *             aff_a, aff_b (float: the frame's brightness I_frame ~ aff_a I_keyframe + aff_b)
 * Parameters: TRACK_UNROLL, TRACK_CU
 */
#include "tracking/channels.h"
#include "common/lsd_constants.h"

static inline void track_residual_block(const track_attr a, const track_warped p,
                                        const track_sample s, const lsd_pose T,
                                        const lsd_camera cam, const float aff_a,
                                        const float aff_b, track_term *out)
{
    const vint valid = (s.valid != 0);
    const vfloat r = (aff_a * a.intensity + aff_b) - s.intensity;
    const vfloat grad2 = s.gx * s.gx + s.gy * s.gy;
    const vint good = (r * r) < (LSD_MAX_DIFF_CONSTANT + LSD_MAX_DIFF_GRAD_MULT * grad2);
    const vfloat Gx = cam.fx * s.gx;
    const vfloat Gy = cam.fy * s.gy;
    const vfloat zzd = p.z * p.z * a.idepth;
    const vfloat g0 = (T.t0 * p.z - T.t2 * p.x) / zzd;
    const vfloat g1 = (T.t1 * p.z - T.t2 * p.y) / zzd;
    const vfloat drdd = Gx * g0 + Gy * g1;
    const vfloat wp = 1.0f / (LSD_CAMERA_PIXEL_NOISE2 + LSD_VAR_WEIGHT * a.var * (drdd * drdd));
    const vfloat e = VFABS(r) * sqrt(wp);
    const vfloat wh = VSEL(LSD_HUBER_D_SE3 / e, (vfloat)1.0f, e < LSD_HUBER_D_SE3);
    const vfloat zero = (vfloat)0.0f;
    out->x = VSEL(zero, p.x, valid);
    out->y = VSEL(zero, p.y, valid);
    out->z = VSEL((vfloat)1.0f, p.z, valid);
    out->gx = VSEL(zero, Gx, valid);
    out->gy = VSEL(zero, Gy, valid);
    out->r = VSEL(zero, r, valid);
    out->w = VSEL(zero, wh * wp, valid);
    out->usage = VSEL(zero, p.usage, valid);
    out->iref = VSEL(zero, a.intensity, valid);
    out->inew = VSEL(zero, s.intensity, valid);
    out->flags = VMASK01(valid) * TRACK_FLAG_IN_BOUNDS + VMASK01(valid & good) * TRACK_FLAG_GOOD;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void track_residual(const uint n_blk, const lsd_pose T, const lsd_camera cam,
                                 const float aff_a, const float aff_b
                                 CH_IN(ch_read_to_residual, track_attr)
                                 CH_IN(ch_project_to_residual, track_warped)
                                 CH_IN(ch_interp_to_residual, track_sample)
                                 CH_OUT(ch_residual_to_accumulate, track_term))
{
    CH_OPEN(ch_read_to_residual);
    CH_OPEN(ch_project_to_residual);
    CH_OPEN(ch_interp_to_residual);
    CH_OPEN(ch_residual_to_accumulate);
    PIPELINE_LOOP
    for (uint i = 0; i < n_blk; ++i) {
        track_attr a;
        track_warped p;
        track_sample s;
        track_term t;
        CH_READ(ch_read_to_residual, a);
        CH_READ(ch_project_to_residual, p);
        CH_READ(ch_interp_to_residual, s);
        track_residual_block(a, p, s, T, cam, aff_a, aff_b, &t);
        CH_WRITE(ch_residual_to_accumulate, t);
    }
    CH_CLOSE_READ(ch_read_to_residual);
    CH_CLOSE_READ(ch_project_to_residual);
    CH_CLOSE_READ(ch_interp_to_residual);
    CH_CLOSE_WRITE(ch_residual_to_accumulate);
}
#endif
