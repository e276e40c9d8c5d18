/* tests/kernels/channel_probe.cl -- test-only stages for the emulated channel layer.
 *
 * tests/test_channels.py builds this file with `-I kernels -w -DLSD_CU=<compute units>` and runs
 * the stages through host/channels.py, exactly as a pipeline's launchers would. The counts are
 * runtime arguments, so a test can make a producer write more than a FIFO holds (overflow) or a
 * consumer read more than was written (underflow) without rebuilding.
 *
 *   probe_produce --ch_probe--> probe_consume          (the producer -> consumer chain)
 *   host --ch_probe--> probe_relay --ch_relayed--> host (the host at both ends)
 *
 * Values: compute unit c of probe_produce writes base + 1000 c + i for i = 0 .. n-1, so every
 * element names the partition and position it came from.
 */
#include "common/channels.h"

CHANNEL(ch_probe, uint, 16)
CHANNEL(ch_relayed, uint, 16)

/* Write n elements into ch_probe (n may exceed the FIFO's capacity). */
STAGE_KERNEL void probe_produce(const uint n, const uint base CH_OUT(ch_probe, uint))
{
    CH_OPEN(ch_probe);
    PIPELINE_LOOP
    for (uint i = 0; i < n; ++i) {
        const uint v = base + 1000u * LSD_CU_ID + i;
        CH_WRITE(ch_probe, v);
    }
    CH_CLOSE_WRITE(ch_probe);
}

/* Read m elements from ch_probe: seen[cu * m + i] = element i, sums[cu] = their sum (mod 2^32). */
STAGE_KERNEL void probe_consume(const uint m, __global uint *restrict sums,
                                __global uint *restrict seen CH_IN(ch_probe, uint))
{
    CH_OPEN(ch_probe);
    uint sum = 0u;
    PIPELINE_LOOP
    for (uint i = 0; i < m; ++i) {
        uint v;
        CH_READ(ch_probe, v);
        seen[(size_t)LSD_CU_ID * m + i] = v;
        sum += v;
    }
    sums[LSD_CU_ID] = sum;
    CH_CLOSE_READ(ch_probe);
}

/* Read n elements from ch_probe and write 3 v + 1 for each into ch_relayed. */
STAGE_KERNEL void probe_relay(const uint n CH_IN(ch_probe, uint) CH_OUT(ch_relayed, uint))
{
    CH_OPEN(ch_probe);
    CH_OPEN(ch_relayed);
    PIPELINE_LOOP
    for (uint i = 0; i < n; ++i) {
        uint v;
        CH_READ(ch_probe, v);
        const uint w = 3u * v + 1u;
        CH_WRITE(ch_relayed, w);
    }
    CH_CLOSE_READ(ch_probe);
    CH_CLOSE_WRITE(ch_relayed);
}
