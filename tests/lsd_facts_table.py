"""The LSD-SLAM constants as literals, copied by hand from shared/reference/lsd-slam-facts.md.

``FACTS`` is what tests/test_constants.py holds both ``lsdflow.constants`` and
``kernels/common/lsd_constants.h`` to: a wrong value typed into both files fails here, because
this table is written independently of them, as the facts sheet prints it (section numbers
are the sheet's). Each row is ``(NAME, value, section)``; the value is the sheet's number (a
product like 0.5^2 written out as the sheet gives it), ``NAME`` the name in
``lsdflow.constants`` (``LSD_<NAME>`` in the header).

``PROJECT_CHOICES`` lists the constants of ``lsdflow.constants`` that are not LSD-SLAM's, with
the reason; a constant in neither table fails the test, so a new constant has to be classified.

Do not generate this file from constants.py: the point is a second, independent transcription.
"""
from __future__ import annotations

#: (name in lsdflow.constants, value from the facts sheet, section of the facts sheet)
FACTS: tuple[tuple[str, object, str], ...] = (
    # §1.1 pyramid / levels
    ("PYRAMID_LEVELS", 5, "§1.1"),
    ("SE3_TRACKING_MIN_LEVEL", 1, "§1.1"),
    ("SE3_TRACKING_MAX_LEVEL", 5, "§1.1"),
    # §1.2 tracker settings (DenseDepthTrackerSettings)
    ("LAMBDA_INITIAL", 0.0, "§1.2"),
    ("LAMBDA_SUCCESS_FAC", 0.5, "§1.2"),
    ("LAMBDA_FAIL_FAC", 2.0, "§1.2"),
    ("STEP_SIZE_MIN", 1e-8, "§1.2, §4.6"),
    ("CONVERGENCE_EPS", 0.999, "§1.2, §4.6"),
    # settings give 5, 20, 50, 100, 100; SlamSystem forces level 4 to 0 for SE3 frame tracking
    ("MAX_ITS_PER_LEVEL", (5, 20, 50, 100, 0), "§1.1, §1.2, §16.2"),
    ("VAR_WEIGHT", 1.0, "§1.2, §4.4"),
    ("HUBER_D_SE3", 1.5, "§1.2, §4.4"),  # huber_d = 3, SE3 uses huber_d / 2
    # §1.3 tracking quality / lost
    ("MAX_DIFF_CONSTANT", 1600.0, "§1.3, §4.3"),  # 40^2
    ("MAX_DIFF_GRAD_MULT", 0.25, "§1.3, §4.3"),  # 0.5^2
    ("MIN_GOODPERGOODBAD_PIXEL", 0.5, "§1.3, §4.6"),
    ("MIN_GOODPERALL_PIXEL", 0.04, "§1.3, §4.6"),
    ("MIN_GOODPERALL_PIXEL_ABSMIN", 0.01, "§1.3, §4.6"),
    ("INITIALIZATION_PHASE_COUNT", 5, "§1.3, §4.7"),
    ("MIN_NUM_MAPPED", 5, "§1.3"),
    # §0 / §1.7: cameraPixelNoise = 4, squared
    ("CAMERA_PIXEL_NOISE2", 16.0, "§0, §1.7, §4.4"),
    # §1.4 depth hypothesis validity / variance
    ("VALIDITY_COUNTER_MAX", 5.0, "§1.4"),
    ("VALIDITY_COUNTER_MAX_VARIABLE", 250.0, "§1.4"),
    ("VALIDITY_COUNTER_INC", 5, "§1.4, §7.8"),
    ("VALIDITY_COUNTER_DEC", 5, "§1.4, §7.8"),
    ("VALIDITY_COUNTER_INITIAL_OBSERVE", 5, "§1.4, §7.7"),
    ("VAL_SUM_MIN_FOR_CREATE", 30, "§1.4, §8.1"),
    ("VAL_SUM_MIN_FOR_KEEP", 24, "§1.4, §8.2"),
    ("VAL_SUM_MIN_FOR_UNBLACKLIST", 100, "§1.4, §8.1"),
    ("MIN_BLACKLIST", -1, "§1.4"),
    ("SUCC_VAR_INC_FAC", 1.01, "§1.4, §7.8"),
    ("FAIL_VAR_INC_FAC", 1.1, "§1.4, §7.8"),
    ("MAX_VAR", 0.25, "§1.4"),  # 0.5^2
    ("VAR_RANDOM_INIT_INITIAL", 0.125, "§1.4, §8.7"),  # 0.5 * MAX_VAR
    ("VAR_GT_INIT_INITIAL", 1e-4, "§1.4, §8.7"),  # 0.01^2
    # §1.5 stereo
    ("MIN_DEPTH", 0.05, "§1.5"),
    ("MAX_EPL_LENGTH_CROP", 30.0, "§1.5, §7.5"),
    ("MIN_EPL_LENGTH_CROP", 3.0, "§1.5, §7.5"),
    ("GRADIENT_SAMPLE_DIST", 1.0, "§1.5, §7.4"),
    ("SAMPLE_POINT_TO_BORDER", 7, "§1.5, §7.5"),
    ("MAX_ERROR_STEREO", 1300.0, "§1.5, §7.5"),
    ("MIN_DISTANCE_ERROR_STEREO", 1.5, "§1.5, §7.5"),
    ("STEREO_EPL_VAR_FAC", 2.0, "§1.5, §7.5"),
    ("MIN_EPL_GRAD_SQUARED", 4.0, "§1.5, §7.4"),  # 2^2
    ("MIN_EPL_LENGTH_SQUARED", 1.0, "§1.5, §7.4"),
    ("MIN_EPL_ANGLE_SQUARED", 0.09, "§1.5, §7.4"),  # 0.3^2
    ("MIN_USE_GRAD", 5.0, "§1.5, §1.7, §16.6"),  # MIN_ABS_GRAD_CREATE = ..._DECREASE = minUseGrad
    ("DIVISION_EPS", 1e-10, "§1.5"),
    # §7.5 line stereo: create searches [0, 1, 20]; lambda in (0.7, 1.4); ends at z >= 0.001;
    # >= 8 px after clipping; not found if E > 4·1300 before sub-pixel, > 1300 + 20·√G after
    ("MAX_IDEPTH_SEARCH", 20.0, "§1.5, §7.5"),
    ("MIN_EPL_LAMBDA", 0.7, "§7.5"),
    ("MAX_EPL_LAMBDA", 1.4, "§7.5"),
    ("MIN_EPL_POINT_DEPTH", 0.001, "§7.5"),
    ("MIN_EPL_LENGTH_CLIPPED", 8.0, "§7.5"),
    ("MAX_ERROR_STEREO_PRE_FAC", 4.0, "§7.5"),
    ("MAX_ERROR_STEREO_GRAD_FAC", 20.0, "§7.5"),
    # §7.6 variance: 4·σ_I²/G; τ = 0.25·(1 + r); c = 0.05 (sub-pixel) / 0.5
    ("PHOTO_DISPARITY_FAC", 4.0, "§7.6"),
    ("GEO_DISPARITY_TAU_FAC", 0.25, "§7.6"),
    ("DISCRETIZATION_VAR", 0.5, "§7.6"),
    ("DISCRETIZATION_VAR_SUBPIXEL", 0.05, "§7.6"),
    # §7.8 validity cap 5 + maxGrad·250/255; skip inc = max(3, tracked/(mapped + 5)) +
    # (floor(L·10000) mod 2), times 3 if L < 1.5
    ("VALIDITY_COUNTER_GRAD_NORM", 255.0, "§7.8"),
    ("SKIP_INC_MIN", 3.0, "§7.8"),
    ("SKIP_MAPPED_OFFSET", 5.0, "§7.8"),
    ("SKIP_PARITY_SCALE", 10000.0, "§7.8"),
    ("SKIP_SHORT_EPL_LENGTH", 1.5, "§7.8"),
    ("SKIP_SHORT_EPL_FAC", 3.0, "§7.8"),
    # §8.3 propagation keeps 2.1 < u' < w−3.1 and 2.1 < v' < h−3.1
    ("PROPAGATE_BORDER_LO", 2.1, "§8.3"),
    ("PROPAGATE_BORDER_HI", 3.1, "§8.3"),
    # §1.2 / §5: the Sim(3) constraint tracker keeps 100 iterations at level 4
    ("SIM3_MAX_ITS_PER_LEVEL", (5, 20, 50, 100, 100), "§1.2, §5"),
    # §1.6 regularisation
    ("REG_DIST_VAR", 0.005625, "§1.6"),  # (0.075 * depthSmoothingFactor)^2, factor 1
    # §0 / §1.7 / §9.1 keyframe selection: the ROS cfg values (settings.cpp has 4 / 3), which
    # are the effective defaults of every ROS run (§0); §15 leaves the choice open, the project
    # reproduces ROS runs
    ("KF_DIST_WEIGHT", 3.0, "§0, §1.7, §9.1"),
    ("KF_USAGE_WEIGHT", 4.0, "§0, §1.7, §9.1"),
)

#: (name in lsdflow.constants, value, why it is the project's and not LSD-SLAM's). Empty today:
#: every constant in lsdflow.constants is from the facts sheet. The project's own design values
#: (lanes, banks, fixed-point formats, ...) are tunables in the params tables, not here.
PROJECT_CHOICES: tuple[tuple[str, object, str], ...] = ()

#: LSD-SLAM values that live outside lsdflow.constants: (where, value, section, tolerance).
#: ``where`` is ``module:attribute[.attribute...]`` (an index as ``[k]``) or ``kernel-file:DEFINE``
#: for a ``#define`` in a kernel source; tolerance 0 means exact (as for FACTS), otherwise the
#: sheet prints the value rounded ("≈") and this is half its last digit.
ELSEWHERE: tuple[tuple[str, object, str, float], ...] = (
    # the Sim(3) constraint tracker's settings use lsdflow.constants.SIM3_MAX_ITS_PER_LEVEL
    ("lsdflow.tracker:SIM3_MAX_ITS_PER_LEVEL", (5, 20, 50, 100, 100), "§1.2, §5", 0.0),
    # permaref quick tracking: the "TestTrack" settings, level 4 only
    ("lsdflow.backend:PERMAREF_SETTINGS.lambda_initial", 0.0, "§1.2, §4.8", 0.0),
    ("lsdflow.backend:PERMAREF_SETTINGS.step_size_min", 1e-3, "§1.2, §4.8", 0.0),
    ("lsdflow.backend:PERMAREF_SETTINGS.convergence_eps", 0.98, "§1.2, §4.8", 0.0),
    ("lsdflow.backend:PERMAREF_SETTINGS.max_its[4]", 5, "§1.2, §4.8", 0.0),
    ("lsdflow.posegraph:LOOPCLOSURE_STRICTNESS", 1.5, "§0, §1.7, §11.4", 0.0),
    ("lsdflow.posegraph:HUBER_CONSTRAINT", 474.3, "§11.4, §16.19", 0.05),
    ("lsdflow.posegraph:HUBER_PARENT_FALLBACK", 474.3 / 5, "§11.5", 0.01),
    # Sim(3) uses huber_d = 3 itself (SE3 uses huber_d / 2)
    ("kernels/sim3/residual.cl:SIM3_HUBER_D", 3.0, "§1.2, §5", 0.0),
)
