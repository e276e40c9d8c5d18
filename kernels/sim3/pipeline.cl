/* kernels/sim3/pipeline.cl -- the dataflow Sim(3) alignment pipeline (keyframe to keyframe,
 * facts 5): six stages in one program. Holds no computation: the channels are declared in
 * kernels/sim3/channels.h, the stages live in their own files (read, project and interp wrap
 * the tracking core's bodies, kernels/tracking/*.h).
 */
#include "sim3/channels.h"
#include "sim3/read.cl"
#include "sim3/project.cl"
#include "sim3/interp.cl"
#include "sim3/depth.cl"
#include "sim3/residual.cl"
#include "sim3/accumulate.cl"
