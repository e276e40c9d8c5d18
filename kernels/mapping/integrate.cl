/* kernels/mapping/integrate.cl -- mapping stage 3.9: depth integration (facts 7.7, 7.8).
 *
 * Per lane, by the check's action and the stereo code (opcode = the outcome, MAP_OP_*):
 *   PASS                      unchanged, OP_NONE
 *   SKIP_GRAD/BLACKLIST/GOOD/TRACKING  unchanged, the matching OP_SKIP_*
 *   INVALIDATE                valid = 0, OP_INVALIDATED
 *   CREATE  code <= CODE_EPL  (EPL; NONE is treated alike) OP_CREATE_EPL, unchanged
 *           code -1..-4       OP_CREATE_OOB/FAILED/NOT_FOUND/ARITH; -2 and -3: blacklisted -= 1
 *           code >= 0         var_obs > MAX_VAR: OP_CREATE_VAR, unchanged; else a new hypothesis
 *                             {valid 1, blacklisted 0, next 0, validity 5, idepth UNZERO(rho),
 *                             var var_obs, sidepth = svar = -1}, OP_CREATED
 *   UPDATE  code <= CODE_EPL  OP_UPDATE_EPL, unchanged;  -1, -3, -4: OP_UPDATE_OOB/NOT_FOUND/ARITH
 *           code -2           validity = max(0, validity - 5), next = 0, var *= 1.1f, and if
 *                             var > MAX_VAR: valid = 0, blacklisted -= 1; OP_UPDATE_FAILED
 *           code >= 0         diff = rho - sidepth; diff*diff > var_obs + svar: var *= 1.1f,
 *                             var > MAX_VAR: valid = 0; OP_UPDATE_INCONSISTENT.  Else the EKF:
 *                             idv = var*1.01f; w = var_obs/(var_obs + idv);
 *                             idepth = UNZERO((1 - w)*rho + w*idepth); idv = idv*w;
 *                             var = idv < var ? idv : var; validity += 5, capped at
 *                             (int)cap when (float)validity > cap, cap = 5 + (maxgrad*250)/255;
 *                             if epl_length < 3: inc = max(3, frames_tracked / (frames_mapped
 *                             + 5)) + ((int)(epl_length*10000) % 2), times 3 if epl_length
 *                             < 1.5, and next = ref_id + inc; OP_UPDATED
 * Other actions do not occur; a code > 0 (CODE_SCAN) never reaches this stage.
 *
 * Channels  : ch_depth_to_integrate (map_obs) in, ch_integrate_to_fill (map_px) out: one block
 *             of MAP_UNROLL pixels per element, rows [r0, r1) at window depth 1 in row-major
 *             order, every pixel of the band (nothing is skipped; a pass-through pixel keeps its
 *             hypothesis and gets its opcode).
 * Arguments : u (map_update: frames_tracked, frames_mapped, ref_id, width, height),
 *             bands (2 ints per compute unit)
 * Parameters: MAP_UNROLL, MAP_CU
 * Functions : inc_base = map_integrate_inc_base(u) once per update, then
 *             map_integrate_block(obs, u, inc_base, &px) per block (the fused kernel calls them).
 * Reference : host/reference/mapping/integrate.py. Launcher: host/mapping/integrate.py.
 */
#include "mapping/channels.h"
#include "mapping/common.h"

/* The skip increment's base, max(3, frames_tracked / (frames_mapped + 5)), the same for every
 * pixel of an update. */
static inline float map_integrate_inc_base(const map_update u)
{
    const float inc = u.frames_tracked / (u.frames_mapped + LSD_SKIP_MAPPED_OFFSET);
    return inc < LSD_SKIP_INC_MIN ? LSD_SKIP_INC_MIN : inc;
}

/* One block: the observation o integrated into its hypothesis (head comment). */
static inline void map_integrate_block(const map_obs o, const map_update u, const float inc_base,
                                       map_px *out)
{
    const map_hyp h = o.h;
    const vint act = o.action;
    const vint code = o.code;
    const vint create = act == MAP_ACT_CREATE;
    const vint update = act == MAP_ACT_UPDATE;
    const vint invalidate = act == MAP_ACT_INVALIDATE;
    const vint skip = (act >= MAP_ACT_SKIP_GRAD) & (act <= MAP_ACT_SKIP_TRACKING);
    if (!VANY(create | update | invalidate)) { /* passes and skips only: the hypothesis stays */
        out->h = h;
        out->h.opcode = VSEL((vint)MAP_OP_NONE, (vint)MAP_OP_SKIP_GRAD + (act - MAP_ACT_SKIP_GRAD), skip);
        out->maxgrad = o.maxgrad;
        out->steps = o.steps;
        return;
    }
    const vint no_line = code <= MAP_CODE_EPL;
    const vint failed = (code < MAP_CODE_OK) & (no_line == 0); /* -1 .. -4 */
    const vint success = code >= MAP_CODE_OK;

    /* --- create ---------------------------------------------------------------------------- */
    const vint c_blacklist = create & ((code == MAP_CODE_FAILED) | (code == MAP_CODE_NOT_FOUND));
    const vint too_uncertain = o.var_obs > LSD_MAX_VAR;
    const vint c_var = create & success & too_uncertain;
    const vint c_new = create & success & (too_uncertain == 0);
    const vint c_op = VSEL(VSEL(VSEL((vint)MAP_OP_CREATED, (vint)MAP_OP_CREATE_VAR, c_var),
                                    (vint)MAP_OP_CREATE_OOB + (MAP_CODE_OOB - code), failed),
                             (vint)MAP_OP_CREATE_EPL, no_line);

    /* --- update: failure -2 ---------------------------------------------------------------- */
    const vint u_fail = update & (code == MAP_CODE_FAILED);
    const vfloat var_up = h.var * LSD_FAIL_VAR_INC_FAC;
    const vint var_out = var_up > LSD_MAX_VAR;
    const vint dec = h.validity - LSD_VALIDITY_COUNTER_DEC;
    const vint validity_fail = VSEL(dec, (vint)0, dec < 0);

    /* --- update: success ------------------------------------------------------------------- */
    const vfloat diff = o.rho - h.sidepth;
    const vint inconsistent = (diff * diff) > (o.var_obs + h.svar);
    const vint u_incons = update & success & inconsistent;
    const vint u_fuse = update & success & (inconsistent == 0);
    vfloat idv = h.var * LSD_SUCC_VAR_INC_FAC;
    const vfloat w = o.var_obs / (o.var_obs + idv);
    const vfloat idepth_fused = map_unzero_v((1.0f - w) * o.rho + w * h.idepth);
    idv = idv * w;
    const vfloat var_fused = VSEL(h.var, idv, idv < h.var);
    const vint inc5 = h.validity + LSD_VALIDITY_COUNTER_INC;
    const vfloat cap = LSD_VALIDITY_COUNTER_MAX +
                       (o.maxgrad * LSD_VALIDITY_COUNTER_MAX_VARIABLE) /
                           LSD_VALIDITY_COUNTER_GRAD_NORM;
    const vint validity_fused = VSEL(inc5, VCONVERT(int, cap), VCONVERT(float, inc5) > cap);
    vfloat inc =
        inc_base + VCONVERT(float, VCONVERT(int, o.epl_length * LSD_SKIP_PARITY_SCALE) % 2);
    inc = VSEL(inc, inc * LSD_SKIP_SHORT_EPL_FAC, o.epl_length < LSD_SKIP_SHORT_EPL_LENGTH);
    const vfloat next_fused = VSEL(h.next_stereo, u.ref_id + inc,
                                     o.epl_length < LSD_MIN_EPL_LENGTH_CROP);
    const vint u_op = VSEL(VSEL(VSEL((vint)MAP_OP_UPDATED, (vint)MAP_OP_UPDATE_INCONSISTENT,
                                           inconsistent),
                                    (vint)MAP_OP_UPDATE_OOB + (MAP_CODE_OOB - code), failed),
                             (vint)MAP_OP_UPDATE_EPL, no_line);

    /* --- compose --------------------------------------------------------------------------- */
    vint op = (vint)MAP_OP_NONE;
    op = VSEL(op, (vint)MAP_OP_INVALIDATED, invalidate);
    op = VSEL(op, (vint)MAP_OP_SKIP_GRAD + (act - MAP_ACT_SKIP_GRAD), skip);
    op = VSEL(op, c_op, create);
    op = VSEL(op, u_op, update);

    const vint removed = invalidate | ((u_fail | u_incons) & var_out);
    vint valid = VSEL(h.valid, (vint)0, removed);
    valid = VSEL(valid, (vint)1, c_new);

    vint blacklisted = h.blacklisted - VMASK01(c_blacklist | (u_fail & var_out));
    blacklisted = VSEL(blacklisted, (vint)0, c_new);

    vint validity = VSEL(h.validity, validity_fail, u_fail);
    validity = VSEL(validity, validity_fused, u_fuse);
    validity = VSEL(validity, (vint)LSD_VALIDITY_COUNTER_INITIAL_OBSERVE, c_new);

    vfloat next_stereo = VSEL(h.next_stereo, (vfloat)0.0f, u_fail | c_new);
    next_stereo = VSEL(next_stereo, next_fused, u_fuse);

    vfloat var = VSEL(h.var, var_up, u_fail | u_incons);
    var = VSEL(var, var_fused, u_fuse);
    var = VSEL(var, o.var_obs, c_new);

    vfloat idepth = VSEL(h.idepth, idepth_fused, u_fuse);
    idepth = VSEL(idepth, map_unzero_v(o.rho), c_new);

    out->h.valid = valid;
    out->h.blacklisted = blacklisted;
    out->h.validity = validity;
    out->h.opcode = op;
    out->h.next_stereo = next_stereo;
    out->h.idepth = idepth;
    out->h.var = var;
    out->h.sidepth = VSEL(h.sidepth, (vfloat)-1.0f, c_new);
    out->h.svar = VSEL(h.svar, (vfloat)-1.0f, c_new);
    out->maxgrad = o.maxgrad;
    out->steps = o.steps;
}

#ifndef LSD_FUNCTIONS_ONLY
STAGE_KERNEL void map_integrate(const map_update u, __global const int *restrict bands
                                CH_IN(ch_depth_to_integrate, map_obs)
                                CH_OUT(ch_integrate_to_fill, map_px))
{
    CH_OPEN(ch_depth_to_integrate);
    CH_OPEN(ch_integrate_to_fill);
    int r0, r1;
    map_rows(bands, 1, u.height, &r0, &r1);
    const int n_blk = (r1 - r0) * (u.width / MAP_UNROLL);
    const float inc_base = map_integrate_inc_base(u);
    PIPELINE_LOOP
    for (int i = 0; i < n_blk; ++i) {
        map_obs o;
        map_px p;
        CH_READ(ch_depth_to_integrate, o);
        map_integrate_block(o, u, inc_base, &p);
        CH_WRITE(ch_integrate_to_fill, p);
    }
    CH_CLOSE_READ(ch_depth_to_integrate);
    CH_CLOSE_WRITE(ch_integrate_to_fill);
}
#endif
