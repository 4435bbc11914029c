"""Laser stripe sensor: joint cross-sections and profile simulation (see docs/sensor.md)."""

from pathcorr.sensor.laser import (
    SensorSpec,
    laser_polyline,
    ray_directions,
    simulate_profile,
    simulate_profiles,
    true_features,
)
from pathcorr.sensor.poses import nominal_pose, perturbed_poses
from pathcorr.sensor.sections import SECTION_KINDS, Section, build_section, section_params

__all__ = [
    "SECTION_KINDS",
    "Section",
    "SensorSpec",
    "build_section",
    "laser_polyline",
    "nominal_pose",
    "perturbed_poses",
    "ray_directions",
    "section_params",
    "simulate_profile",
    "simulate_profiles",
    "true_features",
]
