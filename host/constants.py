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

# --- line stereo and its variance [7.5, 7.6] -------------------------------------------------
MAX_IDEPTH_SEARCH = 20.0        # 1/MIN_DEPTH, top of the searched inverse-depth interval
MIN_EPL_LAMBDA = 0.7            # the scale change lambda must lie in (0.7, 1.4)
MAX_EPL_LAMBDA = 1.4
MIN_EPL_POINT_DEPTH = 0.001     # near and far end in front of the reference camera
MIN_EPL_LENGTH_CLIPPED = 8.0    # segment length after sliding the near end onto the border
MAX_ERROR_STEREO_PRE_FAC = 4.0  # not found before sub-pixel: E > 4 * MAX_ERROR_STEREO
MAX_ERROR_STEREO_GRAD_FAC = 20.0  # not found after: E > MAX_ERROR_STEREO + 20 * sqrt(G)
PHOTO_DISPARITY_FAC = 4.0       # sigma2_photo = 4 * CAMERA_PIXEL_NOISE2 / G
GEO_DISPARITY_TAU_FAC = 0.25    # tau = 0.25 * (1 + tracking residual)
DISCRETIZATION_VAR = 0.5        # discretisation term of the observation variance
DISCRETIZATION_VAR_SUBPIXEL = 0.05

# --- update results: validity cap and stereo skip [7.8] --------------------------------------
VALIDITY_COUNTER_GRAD_NORM = 255.0  # cap = VALIDITY_COUNTER_MAX + maxGrad * 250 / 255
SKIP_INC_MIN = 3.0              # inc = max(3, tracked / (mapped + 5)) + floor(L * 10000) mod 2
SKIP_MAPPED_OFFSET = 5.0
SKIP_PARITY_SCALE = 10000.0
SKIP_SHORT_EPL_LENGTH = 1.5     # if L < 1.5: inc *= 3
SKIP_SHORT_EPL_FAC = 3.0

# --- propagation to a new keyframe [8.3] -----------------------------------------------------
PROPAGATE_BORDER_LO = 2.1       # kept if 2.1 < u' < w - 3.1 (and v' likewise)
PROPAGATE_BORDER_HI = 3.1

# --- Sim(3) constraint tracking [1.2, 5]: keeps 100 iterations at level 4 --------------------
SIM3_MAX_ITS_PER_LEVEL = (5, 20, 50, 100, 100)

# --- regularisation [1.6] --------------------------------------------------------------------
REG_DIST_VAR = 0.075 ** 2

# --- keyframe selection [1.7, 9] (ROS cfg values, which are the effective defaults) ----------
KF_DIST_WEIGHT = 3.0
KF_USAGE_WEIGHT = 4.0
