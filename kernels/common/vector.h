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
 *   - VLOADN(N, p) / VSTOREN(N, v, p) read / write N consecutive scalars at p (any alignment,
 *     any address space);
 *   - VSEL(a, b, m) is select(a, b, m); VISNAN / VISINF are isnan / isinf;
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

/* Vector loads and stores of n consecutive scalars at any address (any alignment), like vloadN /
 * vstoreN. They go through packed structs, which every OpenCL C compiler turns into plain
 * unaligned vector moves, instead of vloadN / vstoreN, which PoCL 3.0 compiles into calls to its
 * kernel library (measured: 3-4x slower, and on the hot paths of every stage). One overloaded
 * inline function per element type and address space (OpenCL 1.2 has no generic pointers). */
#define LSD_PACKED(t, n) LSD_CAT(LSD_CAT(lsd_packed_, t), n)
#define LSD_ACCESSORS_AS(t, n, as)                                                               \
    static inline __attribute__((overloadable)) LSD_CAT(t, n)                                   \
        LSD_CAT(lsd_vload, n)(as const t *ptr) { return ((as const LSD_PACKED(t, n) *)ptr)->lsd_lanes; } \
    static inline __attribute__((overloadable)) void                                           \
        LSD_CAT(lsd_vstore, n)(const LSD_CAT(t, n) val, as t *ptr) { ((as LSD_PACKED(t, n) *)ptr)->lsd_lanes = val; }
/* LSD_NO_GENERIC_ACCESSORS: a build in OpenCL C 2.0 mode only for its program-scope __global
 * variables (mapping row rings, MAP_ROWS_GLOBAL) goes without them (PoCL 3.0 refuses __generic
 * there, and the named address spaces cover every caller). */
#if !defined(LSD_NO_GENERIC_ACCESSORS) && (defined(__opencl_c_generic_address_space) || \
    (defined(__OPENCL_C_VERSION__) && __OPENCL_C_VERSION__ == 200))
/* with generic address spaces, an unqualified pointer parameter is a generic pointer */
#define LSD_ACCESSORS_GENERIC(t, n) LSD_ACCESSORS_AS(t, n, __generic)
#else
#define LSD_ACCESSORS_GENERIC(t, n)
#endif
#define LSD_ACCESSORS_N(t, n)                                                                    \
    typedef struct __attribute__((packed)) { LSD_CAT(t, n) lsd_lanes; } LSD_PACKED(t, n);         \
    LSD_ACCESSORS_AS(t, n, __global)                                                             \
    LSD_ACCESSORS_AS(t, n, __local)                                                              \
    LSD_ACCESSORS_AS(t, n, __private)                                                            \
    LSD_ACCESSORS_GENERIC(t, n)
#define LSD_ACCESSORS(t)                                                                         \
    LSD_ACCESSORS_N(t, 2) LSD_ACCESSORS_N(t, 4) LSD_ACCESSORS_N(t, 8) LSD_ACCESSORS_N(t, 16)
LSD_ACCESSORS(float)
LSD_ACCESSORS(int)
LSD_ACCESSORS(uint)
LSD_ACCESSORS(ushort)
LSD_ACCESSORS(uchar)

#define LSD_VLOAD_1(p) ((p)[0])
#define LSD_VLOAD_2(p) lsd_vload2(p)
#define LSD_VLOAD_4(p) lsd_vload4(p)
#define LSD_VLOAD_8(p) lsd_vload8(p)
#define LSD_VLOAD_16(p) lsd_vload16(p)
#define LSD_VSTORE_1(v, p) ((p)[0] = (v))
#define LSD_VSTORE_2(v, p) lsd_vstore2((v), (p))
#define LSD_VSTORE_4(v, p) lsd_vstore4((v), (p))
#define LSD_VSTORE_8(v, p) lsd_vstore8((v), (p))
#define LSD_VSTORE_16(v, p) lsd_vstore16((v), (p))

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

/* select(a, b, m) written as the ternary operator m ? b : a, which has the same meaning for
 * scalars and vectors (OpenCL C 6.3.i: per lane, by the mask's sign bit) and which compilers
 * inline; PoCL 3.0 turns select() into a library call (measured). Use it everywhere. */
#define VSEL(a, b, m) ((m) ? (b) : (a))
/* isnan / isinf as comparisons (same masks; inlined) */
#define VISNAN(x) ((x) != (x))
#define VISINF(x) (((x) == INFINITY) | ((x) == -INFINITY))

/* 1 if any lane of a mask (from comparisons: 0 / nonzero per lane) is set. OpenCL's any() tests
 * sign bits (a one-lane mask is 0 / 1, which it would miss) and PoCL 3.0 calls a library
 * function for it; this narrows the lanes to bytes and tests them as one integer. */
#if LSD_VEC == 1
#define VANY(m) ((m) != 0)
#elif LSD_VEC == 2
#define VANY(m) (as_ushort(VCONVERT(char, (m))) != 0)
#elif LSD_VEC == 4
#define VANY(m) (as_uint(VCONVERT(char, (m))) != 0)
#elif LSD_VEC == 8
#define VANY(m) (as_ulong(VCONVERT(char, (m))) != 0)
#else
#define VANY(m) (lsd_any16(VCONVERT(char, (m))))
static inline int lsd_any16(const char16 c)
{
    const ulong2 w = as_ulong2(c);
    return (w.s0 | w.s1) != 0;
}
#endif

/* min / max / clamp / fabs inline (PoCL 3.0 calls library functions for fmin, fmax, clamp and
 * fabs, measured). VMAXF(a, b) / VMINF(a, b) keep a where b is NaN, as fmax / fmin do when a is
 * not NaN (callers keep a NaN-free); VCLAMP(x, lo, hi) is clamp for integers; VFABSN clears the
 * sign bit, exactly as fabs. */
#define VMAXF(a, b) VSEL((a), (b), (b) > (a))
#define VMINF(a, b) VSEL((a), (b), (b) < (a))
#define VCLAMP(x, lo, hi) VSEL(VSEL((x), (lo), (x) < (lo)), (hi), (x) > (hi))
#define VFABSN(n, x) LSD_CAT(as_float, LSD_VSUF(n))(LSD_CAT(as_int, LSD_VSUF(n))(x) & 0x7fffffff)
#define VFABS(x) VFABSN(LSD_VEC, x)

/* a mask (nonzero = true) as 0 / 1 per lane */
#define VMASK01(m) VSEL((vint)0, (vint)1, (m))

/* VIOTAN(n): the int vector (0, 1, .., n - 1), a constant. Lane indices built this way stay in
 * registers; an array filled lane by lane and loaded as a vector goes through memory, and with
 * 16 lanes the load stalls on store forwarding (LLVM fills it 8 lanes at a time; measured). */
#define LSD_IOTA_1 0
#define LSD_IOTA_2 ((int2)(0, 1))
#define LSD_IOTA_4 ((int4)(0, 1, 2, 3))
#define LSD_IOTA_8 ((int8)(0, 1, 2, 3, 4, 5, 6, 7))
#define LSD_IOTA_16 ((int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#define VIOTAN(n) LSD_CAT(LSD_IOTA_, n)
#define VIOTA VIOTAN(LSD_VEC)

#define VLANE_LOOP(l) for (int l = 0; l < LSD_VEC; ++l)

/* VLANES_OF(n, F, a, o): F(a, lane) for each lane of the n-lane vector o, as a comma-separated
 * list: (F(a, o.s0), F(a, o.s1), ..) for n > 1, F(a, o) for n == 1. Inside a vector literal it
 * builds a vector lane by lane without a private array, whose whole-vector reload after a lane
 * loop filled it a few lanes at a time would fail store-to-load forwarding (measured on AMD
 * Zen 3). VGATHERN(n, t, p, o): the n-lane vector of t whose lane l is p[o_l], built so
 * (MAP_GATHER 1, TRACK_GATHER 1, the 8-lane unpack and check). */
#define LSD_LANES_OF_1(F, a, o) F(a, o)
#define LSD_LANES_OF_2(F, a, o) F(a, (o).s0), F(a, (o).s1)
#define LSD_LANES_OF_4(F, a, o) F(a, (o).s0), F(a, (o).s1), F(a, (o).s2), F(a, (o).s3)
#define LSD_LANES_OF_8(F, a, o) LSD_LANES_OF_4(F, a, (o).lo), LSD_LANES_OF_4(F, a, (o).hi)
#define LSD_LANES_OF_16(F, a, o) LSD_LANES_OF_8(F, a, (o).lo), LSD_LANES_OF_8(F, a, (o).hi)
#define VLANES_OF(n, F, a, o) LSD_CAT(LSD_LANES_OF_, n)(F, a, o)
#define LSD_ELEMENT_AT(p, i) (p)[(i)]
#define VGATHERN(n, t, p, o) ((VTYPEN(t, n))(VLANES_OF(n, LSD_ELEMENT_AT, (p), o)))

/* VSTREAM16(v, p): store a 16-lane vector to global memory that is written once and not read
 * again soon (a pipeline's output stream), bypassing the caches where the compiler can
 * (non-temporal store: no read-for-ownership of the destination lines; measured on PoCL with two
 * cores: -4 % for the mapping core's records and depth). p must be 64-byte aligned: a buffer's
 * base is (CL_DEVICE_MEM_BASE_ADDR_ALIGN is at least the size of long16) and the callers store
 * whole 64-byte blocks. */
#if defined(__has_builtin)
#if __has_builtin(__builtin_nontemporal_store)
#define LSD_HAVE_NT_STORE 1
#endif
#endif
#ifdef LSD_HAVE_NT_STORE
#define VSTREAM16(v, p) __builtin_nontemporal_store((v), (p))
#else
#define VSTREAM16(v, p) (*(p) = (v))
#endif

/* VSLIDEN(n, a, b, m) for n = 8 or 16 and a constant 0 <= m <= n: lanes m .. n - 1 of a followed
 * by lanes 0 .. m - 1 of b, i.e. the n consecutive elements starting m elements into a..b. One
 * register shuffle instead of an unaligned reload of a just-stored array (which stalls on store
 * forwarding). Clang (PoCL, the Intel and Xilinx FPGA compilers) lowers __builtin_shufflevector
 * directly; other compilers get OpenCL's shuffle2 with the same constant mask. */
#define LSD_SLIDE_IX8(m) (m), (m) + 1, (m) + 2, (m) + 3, (m) + 4, (m) + 5, (m) + 6, (m) + 7
#define LSD_SLIDE_IX16(m) LSD_SLIDE_IX8(m), LSD_SLIDE_IX8((m) + 8)
#define VSLIDEN(n, a, b, m) LSD_CAT(VSHUFFLE2_, n)((a), (b), LSD_CAT(LSD_SLIDE_IX, n)(m))

/* VSHUFFLE2_n(a, b, i0, .., i(n-1)): lane l of the result is lane i_l of the 2n lanes of a, b
 * (constant indices; -1: don't care). */
#ifdef __clang__
#define VSHUFFLE2_8(a, b, ...) __builtin_shufflevector((a), (b), __VA_ARGS__)
#define VSHUFFLE2_16(a, b, ...) __builtin_shufflevector((a), (b), __VA_ARGS__)
#else
#define VSHUFFLE2_8(a, b, ...) shuffle2((a), (b), (uint8)(__VA_ARGS__))
#define VSHUFFLE2_16(a, b, ...) shuffle2((a), (b), (uint16)(__VA_ARGS__))
#endif
/* M(l, p, q) for the lanes l = 0 .. 15: a constant index list for VSHUFFLE2_16 */
#define LSD_LANES16(M, p, q)                                                                     \
    M(0, p, q), M(1, p, q), M(2, p, q), M(3, p, q), M(4, p, q), M(5, p, q), M(6, p, q),          \
        M(7, p, q), M(8, p, q), M(9, p, q), M(10, p, q), M(11, p, q), M(12, p, q), M(13, p, q),  \
        M(14, p, q), M(15, p, q)

/* Horizontal minimum of a ulong8 / ulong16 (halves compared, in a fixed order). */
static inline ulong lsd_hmin_ul2(const ulong2 v) { return v.s1 < v.s0 ? v.s1 : v.s0; }
static inline ulong lsd_hmin_ul4(const ulong4 v) { return lsd_hmin_ul2(v.hi < v.lo ? v.hi : v.lo); }
static inline ulong lsd_hmin_ul8(const ulong8 v) { return lsd_hmin_ul4(v.hi < v.lo ? v.hi : v.lo); }
static inline ulong lsd_hmin_ul16(const ulong16 v) { return lsd_hmin_ul8(v.hi < v.lo ? v.hi : v.lo); }
#define VHMIN_ULONGN(n, v) LSD_CAT(lsd_hmin_ul, n)(v)

#endif /* LSD_COMMON_VECTOR_H */
