/* kernels/common/vector.h -- lanes: the unroll factor of a stage, written as OpenCL vector types.
 *
 * A stage that processes LSD_VEC elements per loop iteration holds them in vector types (one lane
 * per element): `vfloat x` is float when LSD_VEC == 1, float8 when LSD_VEC == 8, and so on. On an
 * FPGA each lane is a copy of the datapath (the thesis's "scaling by adding arithmetic units"); on
 * a CPU a lane is a SIMD lane, which is what makes single-work-item kernels fast on PoCL. The
 * channel elements of such a stage are blocks of LSD_VEC elements (structure of vectors).
 *
 * Conventions that hold for every width:
 *   - comparisons give a vint mask (1 or -1 where true, 0 where false); combine masks with & and |
 *     (never && or ||, which vectors do not have) and use them only through select() or VMASK01;
 *   - VLOAD(p) / VSTORE(v, p) read / write LSD_VEC consecutive scalars at p;
 *   - VCONVERT(int, x) converts lane-wise (convert_int8(x), or convert_int(x) for one lane);
 *   - VLANE_LOOP(l) iterates over the lanes for the few per-lane steps (gathers).
 *
 * LSD_VEC must be defined (1, 2, 4, 8 or 16) before this header is included.
 */
#ifndef LSD_COMMON_VECTOR_H
#define LSD_COMMON_VECTOR_H

#ifndef LSD_VEC
#error "define LSD_VEC (lanes per iteration) before including common/vector.h"
#endif
#if LSD_VEC != 1 && LSD_VEC != 2 && LSD_VEC != 4 && LSD_VEC != 8 && LSD_VEC != 16
#error "LSD_VEC must be 1, 2, 4, 8 or 16"
#endif

#define LSD_CAT_(a, b) a##b
#define LSD_CAT(a, b) LSD_CAT_(a, b)

#if LSD_VEC == 1
#define LSD_VN
#define VLOAD(p) ((p)[0])
#define VSTORE(v, p) ((p)[0] = (v))
#else
#define LSD_VN LSD_VEC
#define VLOAD(p) LSD_CAT(vload, LSD_VN)(0, (p))
#define VSTORE(v, p) LSD_CAT(vstore, LSD_VN)((v), 0, (p))
#endif

/* VTYPE(float) is float, float2, ..., float16 */
#define VTYPE(t) LSD_CAT(t, LSD_VN)
#define VCONVERT(t, x) LSD_CAT(LSD_CAT(convert_, t), LSD_VN)(x)

typedef VTYPE(float) vfloat;
typedef VTYPE(int) vint;
typedef VTYPE(uint) vuint;
typedef VTYPE(ushort) vushort;
typedef VTYPE(uchar) vuchar;

/* a mask (nonzero = true) as 0 / 1 per lane */
#define VMASK01(m) select((vint)0, (vint)1, (m))

#define VLANE_LOOP(l) for (int l = 0; l < LSD_VEC; ++l)

#endif /* LSD_COMMON_VECTOR_H */
