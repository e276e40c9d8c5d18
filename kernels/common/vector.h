/* kernels/common/vector.h -- lanes: the unroll factor of a stage, written as OpenCL vector types.
 *
 * A stage that processes N elements per loop iteration holds them in vector types (one lane per
 * element): VTYPEN(float, 8) is float8, VTYPEN(float, 1) is float. On an FPGA each lane is a copy
 * of the datapath (the thesis's "scaling by adding arithmetic units"); on a CPU a lane is a SIMD
 * lane, which is what makes single-work-item kernels fast on PoCL. The channel elements of such a
 * stage are blocks of N elements (structure of vectors).
 *
 * The default width LSD_VEC (defined by the pipeline's params header before this file) gets
 * short names: vfloat, vint, ..., VLOAD, VSTORE, VCONVERT, VLANE_LOOP. Other widths use the
 * N-suffixed macros (the mapping core's fast part runs at its own width).
 *
 * Conventions that hold for every width:
 *   - comparisons give a mask (nonzero where true, 0 where false); combine masks with & and |
 *     (never && or ||, which vectors do not have) and use them only through select() or VMASK01;
 *     flags that travel in channels are plain 0/1 ints, turned back into masks with (x != 0);
 *   - VLOADN(N, p) / VSTOREN(N, v, p) read / write N consecutive scalars at p;
 *   - VCONVERTN(int, N, x) converts lane-wise (convert_int8(x), or convert_int(x) for one lane).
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

/* type suffix of a width: nothing for 1 lane */
#define LSD_VSUF_1
#define LSD_VSUF_2 2
#define LSD_VSUF_4 4
#define LSD_VSUF_8 8
#define LSD_VSUF_16 16
#define LSD_VSUF(n) LSD_CAT(LSD_VSUF_, n)

#define LSD_VLOAD_1(p) ((p)[0])
#define LSD_VLOAD_2(p) vload2(0, (p))
#define LSD_VLOAD_4(p) vload4(0, (p))
#define LSD_VLOAD_8(p) vload8(0, (p))
#define LSD_VLOAD_16(p) vload16(0, (p))
#define LSD_VSTORE_1(v, p) ((p)[0] = (v))
#define LSD_VSTORE_2(v, p) vstore2((v), 0, (p))
#define LSD_VSTORE_4(v, p) vstore4((v), 0, (p))
#define LSD_VSTORE_8(v, p) vstore8((v), 0, (p))
#define LSD_VSTORE_16(v, p) vstore16((v), 0, (p))

/* VTYPEN(float, 8) is float8; VTYPEN(float, 1) is float */
#define VTYPEN(t, n) LSD_CAT(t, LSD_VSUF(n))
#define VLOADN(n, p) LSD_CAT(LSD_VLOAD_, n)(p)
#define VSTOREN(n, v, p) LSD_CAT(LSD_VSTORE_, n)(v, p)
#define VCONVERTN(t, n, x) LSD_CAT(LSD_CAT(convert_, t), LSD_VSUF(n))(x)

/* the default width */
#define VTYPE(t) VTYPEN(t, LSD_VEC)
#define VLOAD(p) VLOADN(LSD_VEC, p)
#define VSTORE(v, p) VSTOREN(LSD_VEC, v, p)
#define VCONVERT(t, x) VCONVERTN(t, LSD_VEC, x)

typedef VTYPE(float) vfloat;
typedef VTYPE(int) vint;
typedef VTYPE(uint) vuint;
typedef VTYPE(ushort) vushort;
typedef VTYPE(uchar) vuchar;

/* a mask (nonzero = true) as 0 / 1 per lane */
#define VMASK01(m) select((vint)0, (vint)1, (m))

#define VLANE_LOOP(l) for (int l = 0; l < LSD_VEC; ++l)

#endif /* LSD_COMMON_VECTOR_H */
