/* kernels/common/channels.h -- the channel and attribute layer.
 *
 * This is the ONLY file under kernels/ that knows about vendors. Stage bodies use the macros below
 * and never test the backend themselves. One define chooses the backend:
 *
 *   LSD_BACKEND = LSD_BACKEND_EMULATED (0, default)
 *       A channel is a FIFO in global memory passed as kernel arguments (put last), sized for the
 *       whole stream; the host enqueues the stages one after another on one in-order queue. This
 *       is the only backend PoCL can run (no pipes, no Intel channels, program-scope globals do not
 *       carry values between kernels: see shared/reference/opencl-on-pocl.md). It is
 *       deterministic and cannot deadlock; instead of deadlocking it COUNTS: every FIFO records how
 *       many elements were written and read, a write beyond the capacity is dropped (never
 *       corrupting memory) and the host reports the overflow, and a read beyond what was written
 *       (which would block forever on hardware) is reported as an underflow.
 *   LSD_BACKEND = LSD_BACKEND_INTEL (1)
 *       cl_intel_channels: program-scope `channel T name[LSD_CU] __attribute__((depth(D)))`,
 *       read_channel_intel / write_channel_intel, one channel per compute unit.
 *   LSD_BACKEND = LSD_BACKEND_XILINX (2)
 *       OpenCL 2.0 program-scope pipes with xcl_reqd_pipe_depth, read_pipe_block /
 *       write_pipe_block. Xilinx replicates compute units at link time (v++ --nk), so this
 *       backend requires LSD_CU == 1 in the source.
 *
 * Writing a stage (see kernels/tracking/project.cl for a complete one):
 *
 *   STAGE_KERNEL void stage(const uint n, ...scalars...
 *                           CH_IN(ch_a_to_b, elem_a)        <- no comma before: the macro has it
 *                           CH_OUT(ch_b_to_c, elem_b))
 *   {
 *       CH_OPEN(ch_a_to_b);
 *       CH_OPEN(ch_b_to_c);
 *       PIPELINE_LOOP
 *       for (uint i = 0; i < n; ++i) {
 *           elem_a a; CH_READ(ch_a_to_b, a);              <- the second argument is an lvalue
 *           elem_b b = work(a);
 *           CH_WRITE(ch_b_to_c, b);                        <- so is this one
 *       }
 *       CH_CLOSE_READ(ch_a_to_b);
 *       CH_CLOSE_WRITE(ch_b_to_c);
 *   }
 *
 * A stage kernel must have at least one ordinary argument before its channels. A wiring file
 * declares every channel once at program scope with CHANNEL(name, type, depth) and then includes
 * the stage files (gemm_hls Top.cpp style); in emulation CHANNEL expands to nothing.
 *
 * Compute units: LSD_CU parallel copies of a pipeline, each taking a partition of the stream.
 * LSD_CU_ID is the index of the copy a kernel instance belongs to. In emulation the host enqueues
 * each stage once with global size LSD_CU and local size 1, so PoCL runs the copies on separate
 * cores; each copy uses its own slice of every FIFO.
 *
 * Emulated channel arguments, in order: `name_fifo` (LSD_CU * name_cap elements of the element
 * type), `name_ctl` (a uint status buffer shared by the whole pipeline), `name_slot` (the index of
 * this channel's 2*LSD_CU counters in it: [slot + 2*cu] = elements written, [slot + 2*cu + 1] =
 * elements read) and `name_cap` (capacity per compute unit). host/channels.py allocates and binds
 * them from a pipeline's channel graph and checks the counters after every run.
 */
#ifndef LSD_COMMON_CHANNELS_H
#define LSD_COMMON_CHANNELS_H

#define LSD_BACKEND_EMULATED 0
#define LSD_BACKEND_INTEL 1
#define LSD_BACKEND_XILINX 2

#ifndef LSD_BACKEND
#define LSD_BACKEND LSD_BACKEND_EMULATED
#endif

#ifndef LSD_CU
#define LSD_CU 1
#endif
#if LSD_CU < 1 || LSD_CU > 16
#error "LSD_CU (compute units) must be in 1..16"
#endif

#define LSD_STR_(x) #x
#define LSD_STR(x) LSD_STR_(x)
#define LSD_PRAGMA(x) _Pragma(LSD_STR(x))

/* Loop unrolling is understood by every backend (and by PoCL). */
#define UNROLL_LOOP(n) LSD_PRAGMA(unroll n)

#if LSD_BACKEND == LSD_BACKEND_EMULATED
/* ------------------------------------------------------------------ emulated (PoCL, GPUs) -- */
#define STAGE_KERNEL __kernel __attribute__((reqd_work_group_size(1, 1, 1)))
#define LSD_CU_ID ((uint)get_global_id(0))
#define PIPELINE_LOOP
#define IVDEP
#define REGISTER_ARRAY

#define CHANNEL(name, type, fifo_depth)
#define CH_IN(name, type)                                                                     \
    , __global const type *restrict name##_fifo, __global uint *restrict name##_ctl,          \
        const uint name##_slot, const uint name##_cap
#define CH_OUT(name, type)                                                                    \
    , __global type *restrict name##_fifo, __global uint *restrict name##_ctl,                \
        const uint name##_slot, const uint name##_cap
#define CH_OPEN(name)                                                                         \
    uint name##_pos = 0u;                                                                     \
    const size_t name##_base = (size_t)LSD_CU_ID * (size_t)name##_cap
/* A read past the end returns the last slot (in bounds) and is counted; the host reports it. */
#define CH_READ(name, var)                                                                    \
    do {                                                                                      \
        (var) = name##_fifo[name##_base + (size_t)min(name##_pos, name##_cap - 1u)];          \
        name##_pos++;                                                                         \
    } while (0)
/* A write past the capacity is dropped and counted; the host reports the overflow. */
#define CH_WRITE(name, var)                                                                   \
    do {                                                                                      \
        if (name##_pos < name##_cap) name##_fifo[name##_base + (size_t)name##_pos] = (var);   \
        name##_pos++;                                                                         \
    } while (0)
#define CH_CLOSE_WRITE(name) (name##_ctl[name##_slot + 2u * LSD_CU_ID] = name##_pos)
#define CH_CLOSE_READ(name) (name##_ctl[name##_slot + 2u * LSD_CU_ID + 1u] = name##_pos)

#elif LSD_BACKEND == LSD_BACKEND_INTEL
/* ------------------------------------------------------------------ Intel FPGA SDK -------- */
#pragma OPENCL EXTENSION cl_intel_channels : enable
#define STAGE_KERNEL                                                                          \
    __kernel __attribute__((max_global_work_dim(0))) __attribute__((num_compute_units(LSD_CU)))
#define LSD_CU_ID ((uint)get_compute_id(0))
#define PIPELINE_LOOP LSD_PRAGMA(ii 1)
#define IVDEP LSD_PRAGMA(ivdep)
#define REGISTER_ARRAY __attribute__((register))

/* (the depth parameter must not be called `depth`: it would replace the attribute's name too) */
#define CHANNEL(name, type, fifo_depth)                                                       \
    channel type name[LSD_CU] __attribute__((depth(fifo_depth)));
#define CH_IN(name, type)
#define CH_OUT(name, type)
#define CH_OPEN(name) (void)0
#define CH_READ(name, var) ((var) = read_channel_intel(name[LSD_CU_ID]))
#define CH_WRITE(name, var) write_channel_intel(name[LSD_CU_ID], (var))
#define CH_CLOSE_WRITE(name) (void)0
#define CH_CLOSE_READ(name) (void)0

#elif LSD_BACKEND == LSD_BACKEND_XILINX
/* ------------------------------------------------------------------ Xilinx Vitis ---------- */
#if LSD_CU != 1
#error "xilinx backend: compute units are replicated by the linker (v++ --nk); build with LSD_CU=1"
#endif
#define STAGE_KERNEL __kernel __attribute__((reqd_work_group_size(1, 1, 1)))
#define LSD_CU_ID 0u
#define PIPELINE_LOOP __attribute__((xcl_pipeline_loop(1)))
#define IVDEP
#define REGISTER_ARRAY __attribute__((xcl_array_partition(complete, 0)))

#define CHANNEL(name, type, fifo_depth)                                                       \
    pipe type name __attribute__((xcl_reqd_pipe_depth(fifo_depth)));
#define CH_IN(name, type)
#define CH_OUT(name, type)
#define CH_OPEN(name) (void)0
#define CH_READ(name, var) read_pipe_block(name, &(var))
#define CH_WRITE(name, var) write_pipe_block(name, &(var))
#define CH_CLOSE_WRITE(name) (void)0
#define CH_CLOSE_READ(name) (void)0

#else
#error "LSD_BACKEND must be LSD_BACKEND_EMULATED (0), LSD_BACKEND_INTEL (1) or LSD_BACKEND_XILINX (2)"
#endif

#endif /* LSD_COMMON_CHANNELS_H */
