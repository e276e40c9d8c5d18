"""Launchers of the Sim(3) keyframe-to-keyframe alignment pipeline (``kernels/sim3/``), one
module per stage, the pipeline (:mod:`.pipeline`) and the alignment over levels (:mod:`.align`)."""
