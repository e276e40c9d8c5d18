"""Constants of the original LSD-SLAM (shared/reference/lsd-slam-facts.md; section in brackets).

The ones kernels use are also in ``kernels/common/lsd_constants.h`` (``LSD_<NAME>``);
tests/test_constants.py checks that the two files agree.
"""
from __future__ import annotations

# --- pyramid [1.1] ---------------------------------------------------------------------------
PYRAMID_LEVELS = 5              # levels 0..4; sizes must be multiples of 16
SE3_TRACKING_MIN_LEVEL = 1      # finest level used for tracking
SE3_TRACKING_MAX_LEVEL = 5      # tracking runs levels MAX-1 = 4 down to MIN = 1

# --- tracking [1.2, 1.3, 4.3, 4.4] -----------------------------------------------------------
MAX_DIFF_CONSTANT = 1600.0      # 40^2, constant part of the per-point good test
MAX_DIFF_GRAD_MULT = 0.25       # 0.5^2, gradient part of the good test
CAMERA_PIXEL_NOISE2 = 16.0      # cameraPixelNoise^2
VAR_WEIGHT = 1.0
HUBER_D_SE3 = 1.5               # huber_d / 2

LAMBDA_INITIAL = 0.0
LAMBDA_SUCCESS_FAC = 0.5
LAMBDA_FAIL_FAC = 2.0
STEP_SIZE_MIN = 1e-8            # compared with the squared step
CONVERGENCE_EPS = 0.999         # error ratio new/old above which a level ends
#: maximum LM iterations per level 0..4 for SE3 frame tracking (level 4 forced to 0 by SlamSystem)
MAX_ITS_PER_LEVEL = (5, 20, 50, 100, 0)

MIN_GOODPERGOODBAD_PIXEL = 0.5
MIN_GOODPERALL_PIXEL = 0.04
MIN_GOODPERALL_PIXEL_ABSMIN = 0.01
INITIALIZATION_PHASE_COUNT = 5
MIN_NUM_MAPPED = 5

# --- depth hypotheses [1.4] ------------------------------------------------------------------
VALIDITY_COUNTER_MAX = 5.0
VALIDITY_COUNTER_MAX_VARIABLE = 250.0
VALIDITY_COUNTER_INC = 5
VALIDITY_COUNTER_DEC = 5
VALIDITY_COUNTER_INITIAL_OBSERVE = 5
VAL_SUM_MIN_FOR_CREATE = 30
VAL_SUM_MIN_FOR_KEEP = 24
VAL_SUM_MIN_FOR_UNBLACKLIST = 100
MIN_BLACKLIST = -1
SUCC_VAR_INC_FAC = 1.01
FAIL_VAR_INC_FAC = 1.1
MAX_VAR = 0.25
VAR_RANDOM_INIT_INITIAL = 0.125
VAR_GT_INIT_INITIAL = 1e-4

# --- stereo [1.5] ----------------------------------------------------------------------------
MIN_DEPTH = 0.05
MAX_EPL_LENGTH_CROP = 30.0
MIN_EPL_LENGTH_CROP = 3.0
GRADIENT_SAMPLE_DIST = 1.0
SAMPLE_POINT_TO_BORDER = 7
MAX_ERROR_STEREO = 1300.0
MIN_DISTANCE_ERROR_STEREO = 1.5
STEREO_EPL_VAR_FAC = 2.0
MIN_EPL_GRAD_SQUARED = 4.0
MIN_EPL_LENGTH_SQUARED = 1.0
MIN_EPL_ANGLE_SQUARED = 0.09
MIN_USE_GRAD = 5.0
DIVISION_EPS = 1e-10

# --- regularisation [1.6] --------------------------------------------------------------------
REG_DIST_VAR = 0.075 ** 2

# --- keyframe selection [1.7, 9] (ROS cfg values, which are the effective defaults) ----------
KF_DIST_WEIGHT = 3.0
KF_USAGE_WEIGHT = 4.0
