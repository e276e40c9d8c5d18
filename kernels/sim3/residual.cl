/* kernels/sim3/residual.cl -- Sim(3) stage 5: photometric and depth residuals, Sim(3) weights.
 *
 * Per point (facts 5; S = reference -> target with translation t, p' = (x, y, z) = s R p + t,
 * d = reference inverse depth, s_d = var_weight * reference variance):
 *   rp     = I_ref - I_tgt(u, v)
 *   good   = rp^2 < 1600 + 0.25 (dx^2 + dy^2)        (target half-differences at (u, v), 4.3)
 *   ESM    : (ex, ey) = 1/2 ((dx, dy) + Q (kx, ky))   (Q: roll block of R, (kx, ky): reference
 *            gradient at the keypoint); Gx = fx ex, Gy = fy ey
 *   g0     = (t_x z - t_z x) / (z^2 d),  g1 = (t_y z - t_z y) / (z^2 d),  g2 = (z - t_z) / (z^2 d)
 *   w_p    = 1 / (16 + s_d (Gx g0 + Gy g1)^2)
 *   depth  : only where the target has a depth at the rounded pixel (sim3_target.valid):
 *            rd = 1/z - idepth_tgt,  w_d = 1 / (var_tgt + g2^2 s_d)
 *   e      = |rp| sqrt(w_p) + |rd| sqrt(w_d)  (second term only with depth)
 *   w_h    = 1 if e < 3 else 3 / e            (Huber on the sum, huber_d = 3)
 *   W_p    = w_h w_p,  W_d = w_h w_d (0 without depth)
 * An out-of-bounds lane leaves as zeros (z = 1) with flags 0.
 *
 * Channels  : ch_read_to_residual       (sim3_attr)    in,  n_blk blocks per compute unit
 *             ch_project_to_residual    (track_warped) in,  n_blk blocks per compute unit
 *             ch_interp_to_residual     (track_sample) in,  n_blk blocks per compute unit
 *             ch_depth_to_residual      (sim3_target)  in,   n_blk blocks per compute unit
 *             ch_residual_to_accumulate (sim3_term)    out, n_blk blocks per compute unit
 * Arguments : n_blk, T (lsd_pose: s R, t; only t is used here), Q (sim3_roll), cam
 * Parameters: SIM3_UNROLL, SIM3_CU
 */
#include "sim3/channels.h"
#include "common/lsd_constants.h"

/* huber_d for Sim(3): the full width (SE3 uses half of it, LSD_HUBER_D_SE3) [facts 1.2, 5] */
#define SIM3_HUBER_D 3.0f

static inline void sim3_residual_block(const sim3_attr a, const track_warped p,
                                       const track_sample s, const sim3_target d,
                                       const lsd_pose T, const sim3_roll Q,
                                       const lsd_camera cam, sim3_term *out)
{
    const vint valid = (s.valid != 0);
    const vint has_depth = valid & (d.valid != 0);
    const vfloat rp = a.intensity - s.intensity;
    const vfloat grad2 = s.gx * s.gx + s.gy * s.gy;
    const vint good = (rp * rp) < (LSD_MAX_DIFF_CONSTANT + LSD_MAX_DIFF_GRAD_MULT * grad2);
    const vfloat ex = 0.5f * (s.gx + (Q.q00 * a.gx + Q.q01 * a.gy));
    const vfloat ey = 0.5f * (s.gy + (Q.q10 * a.gx + Q.q11 * a.gy));
    const vfloat Gx = cam.fx * ex;
    const vfloat Gy = cam.fy * ey;
    const vfloat zzd = p.z * p.z * a.idepth;
    const vfloat g0 = (T.t0 * p.z - T.t2 * p.x) / zzd;
    const vfloat g1 = (T.t1 * p.z - T.t2 * p.y) / zzd;
    const vfloat g2 = (p.z - T.t2) / zzd;
    const vfloat sd = LSD_VAR_WEIGHT * a.var;
    const vfloat drpdd = Gx * g0 + Gy * g1;
    const vfloat wp = 1.0f / (LSD_CAMERA_PIXEL_NOISE2 + sd * (drpdd * drpdd));
    const vfloat rd = 1.0f / p.z - d.idepth;
    const vfloat wd = 1.0f / (d.var + (g2 * g2) * sd);
    const vfloat zero = (vfloat)0.0f;
    const vfloat e = VFABS(rp) * sqrt(wp) + VSEL(zero, VFABS(rd) * sqrt(wd), has_depth);
    const vfloat wh = VSEL(SIM3_HUBER_D / e, (vfloat)1.0f, e < SIM3_HUBER_D);
    out->x = VSEL(zero, p.x, valid);
    out->y = VSEL(zero, p.y, valid);
    out->z = VSEL((vfloat)1.0f, p.z, valid);
    out->gx = VSEL(zero, Gx, valid);
    out->gy = VSEL(zero, Gy, valid);
    out->rp = VSEL(zero, rp, valid);
    out->wp = VSEL(zero, wh * wp, valid);
    out->rd = VSEL(zero, rd, has_depth);
    out->wd = VSEL(zero, wh * wd, has_depth);
    out->usage = VSEL(zero, p.usage, valid);
    out->flags = VMASK01(valid) * SIM3_FLAG_IN_BOUNDS + VMASK01(valid & good) * SIM3_FLAG_GOOD +
                 VMASK01(has_depth) * SIM3_FLAG_DEPTH;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void sim3_residual(const uint n_blk, const lsd_pose T, const sim3_roll Q,
                                const lsd_camera cam
                                CH_IN(ch_read_to_residual, sim3_attr)
                                CH_IN(ch_project_to_residual, track_warped)
                                CH_IN(ch_interp_to_residual, track_sample)
                                CH_IN(ch_depth_to_residual, sim3_target)
                                CH_OUT(ch_residual_to_accumulate, sim3_term))
{
    CH_OPEN(ch_read_to_residual);
    CH_OPEN(ch_project_to_residual);
    CH_OPEN(ch_interp_to_residual);
    CH_OPEN(ch_depth_to_residual);
    CH_OPEN(ch_residual_to_accumulate);
    PIPELINE_LOOP
    for (uint i = 0; i < n_blk; ++i) {
        sim3_attr a;
        track_warped p;
        track_sample s;
        sim3_target d;
        sim3_term t;
        CH_READ(ch_read_to_residual, a);
        CH_READ(ch_project_to_residual, p);
        CH_READ(ch_interp_to_residual, s);
        CH_READ(ch_depth_to_residual, d);
        sim3_residual_block(a, p, s, d, T, Q, cam, &t);
        CH_WRITE(ch_residual_to_accumulate, t);
    }
    CH_CLOSE_READ(ch_read_to_residual);
    CH_CLOSE_READ(ch_project_to_residual);
    CH_CLOSE_READ(ch_interp_to_residual);
    CH_CLOSE_READ(ch_depth_to_residual);
    CH_CLOSE_WRITE(ch_residual_to_accumulate);
}
#endif
