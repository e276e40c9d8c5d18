"""Mirrors of the codes in kernels/mapping/common.h (tests/mapping/test_codes.py checks them)."""
from __future__ import annotations

# dispatch decision of the keypoint check
ACT_PASS, ACT_INVALIDATE, ACT_SKIP_GRAD, ACT_SKIP_BLACKLIST = 0, 1, 2, 3
ACT_SKIP_GOOD, ACT_SKIP_TRACKING, ACT_CREATE, ACT_UPDATE = 4, 5, 6, 7

# stereo codes
CODE_OK, CODE_OOB, CODE_FAILED, CODE_NOT_FOUND, CODE_ARITH = 0, -1, -2, -3, -4
CODE_EPL, CODE_NONE, CODE_SCAN = -5, -6, 1

# op-codes (low 5 bits: outcome of the observation; high bits: filter flags)
OP_NAMES = [
    "none", "invalidated_grad", "skip_grad", "skip_blacklist", "skip_good", "skip_tracking",
    "create_epl", "update_epl", "created", "create_oob", "create_failed", "create_not_found",
    "create_arith", "create_var", "updated", "update_oob", "update_failed", "update_not_found",
    "update_arith", "update_inconsistent",
]
OP = {name: i for i, name in enumerate(OP_NAMES)}
OP_OUTCOMES = len(OP_NAMES)  # 20
OP_OUTCOME_MASK = 31
OP_FILLED, OP_REG_REMOVED, OP_OCCLUDED = 32, 64, 128

MAX_STEPS = 40
MAX_SAMPLES = MAX_STEPS + 4

# statistics layout (per compute unit)
STAT_OUTCOME = 0
STAT_FILLED = OP_OUTCOMES
STAT_REG_REMOVED = OP_OUTCOMES + 1
STAT_OCCLUDED = OP_OUTCOMES + 2
STAT_VALID = OP_OUTCOMES + 3
STAT_DEPTH_SET = OP_OUTCOMES + 4
STAT_STEPS = OP_OUTCOMES + 5
STATS = STAT_STEPS + MAX_STEPS + 1
# float statistics layout (per output row)
FSTAT_SIDEPTH_VALID, FSTAT_SIDEPTH_SET = 0, 1
FSTATS = 2
