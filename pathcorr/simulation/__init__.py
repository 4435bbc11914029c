"""The cell simulator: the ground-truth world for runs, tests and studies, and the jobs on it.

The only place that knows the truth: :mod:`.truth` (the world), :mod:`.motion` (fly-by LIN
motion), :mod:`.runs` (training and measurement runs), :mod:`.sensor_source` (the simulator as
a station's sensor), :mod:`.controller` (the measurement robot driving a station in-process),
:mod:`.apply` (application robots applying tables); on top of them the main job
(:mod:`.job`, its report :mod:`.job_report` and archive :mod:`.job_archive`), the Monte-Carlo
(:mod:`.montecarlo`) and the robot controllers that drive a server (:mod:`.robot_sim`).
Production code never imports this package.
"""

from .job import JobResult, run_job
from .montecarlo import MonteCarlo, monte_carlo
from .sensor_source import SimulatedSensor
from .truth import Truth, draw_truth

__all__ = ["JobResult", "MonteCarlo", "SimulatedSensor", "Truth", "draw_truth", "monte_carlo", "run_job"]
