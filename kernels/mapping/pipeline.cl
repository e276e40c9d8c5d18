/* kernels/mapping/pipeline.cl -- the dataflow mapping pipeline: the twelve stages of thesis
 * Fig. 5.2 / 5.9 in one program. Holds no computation (gemm_hls Top.cpp style): the channels are
 * declared in kernels/mapping/channels.h, the stages live in their own files.
 */
#include "mapping/channels.h"
#include "mapping/unpack.cl"
#include "mapping/check.cl"
#include "mapping/epipolar.cl"
#include "mapping/generate.cl"
#include "mapping/fetch.cl"
#include "mapping/subpixel.cl"
#include "mapping/lpu.cl"
#include "mapping/depth.cl"
#include "mapping/integrate.cl"
#include "mapping/fill.cl"
#include "mapping/regularize.cl"
#include "mapping/pack.cl"
