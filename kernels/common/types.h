/* kernels/common/types.h -- kernel-argument structs shared by all pipelines.
 *
 * Scalar fields only (no vector members), so the host mirrors them with plain NumPy structured
 * dtypes (host/cltypes.py) and the layout is the same on every compiler. A test checks the sizes.
 */
#ifndef LSD_COMMON_TYPES_H
#define LSD_COMMON_TYPES_H

/* The NumPy references (host/reference/) round every operation separately; letting the compiler
 * contract a*b+c into one fma would make kernels and references differ in the last bits and,
 * at thresholds, in their decisions. */
#pragma OPENCL FP_CONTRACT OFF

/* A rigid transform p' = R p + t, row-major rotation, translation in the fourth column. */
typedef struct {
    float r00, r01, r02, t0;
    float r10, r11, r12, t1;
    float r20, r21, r22, t2;
} lsd_pose;

/* Pinhole intrinsics of one pyramid level; integer pixel coordinates are pixel centres. */
typedef struct {
    float fx, fy, cx, cy;
    int width, height;
    int pad0, pad1;
} lsd_camera;

#endif /* LSD_COMMON_TYPES_H */
