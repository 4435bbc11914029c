"""The cell simulator: the ground-truth world for runs, tests and studies.

The only place that knows the truth. See :mod:`pathcorr.simulation.truth` (the world),
:mod:`pathcorr.simulation.motion` (fly-by LIN motion) and :mod:`pathcorr.simulation.runs`
(training and measurement runs).
"""
