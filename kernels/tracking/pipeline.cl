/* kernels/tracking/pipeline.cl -- the dataflow tracking pipeline: the five stages of thesis
 * Fig. 4.2 in one program. Holds no computation (gemm_hls Top.cpp style): the channels are
 * declared in kernels/tracking/channels.h, the stages live in their own files.
 */
#include "tracking/channels.h"
#include "tracking/read.cl"
#include "tracking/project.cl"
#include "tracking/interp.cl"
#include "tracking/residual.cl"
#include "tracking/accumulate.cl"
