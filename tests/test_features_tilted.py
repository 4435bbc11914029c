"""Step edges whose surfaces are not parallel, from a generator independent of the simulator.

Orthographic rays (along the sensor's z) on a polyline: an upper surface ending at the
corner, a flank perpendicular to it (visible or hidden, depending on its lean), and the base
surface beyond the flank's foot at another angle; base angles up to +-20 deg, the upper
surface tilted up to +-5 deg against it, heights 0.5-5 mm, 0.02 mm range noise, 2 % outliers
(+-5 mm along the ray) and 5 % dropouts. The truth is the corner and the base angle as drawn.
No profile may come back ``ok`` with its pivot more than 0.1 mm wrong (a silent error):
before the upper surface was decided at the break, ~4 % did (the flank's foot, or an outlier
on the upper surface's extension, taken for the corner).
"""

import math

import numpy as np
import pytest

from pathcorr.features import extract_batch

SILENT = 1e-4
"""A pivot error (m) above which an ``ok`` profile is a silent error."""


def step_profiles(rng: np.random.Generator, count: int, n: int, fov: float = 0.04,
                  noise: float = 2e-5, outliers: float = 0.02, dropouts: float = 0.05):
    """``count`` profiles (count, n, 2) [y, z] m and their truth (count, 3) [y, z, base angle]."""
    profiles = np.full((count, n, 2), np.nan)
    truth = np.empty((count, 3))
    ys = np.linspace(-fov / 2, fov / 2, n)
    for k in range(count):
        corner = np.array([rng.uniform(-0.005, 0.005), rng.uniform(0.09, 0.11)])
        base = math.radians(rng.uniform(-20.0, 20.0))
        upper = base + math.radians(rng.uniform(-5.0, 5.0))
        height = rng.uniform(0.5e-3, 5e-3)
        side = rng.choice([-1.0, 1.0])  # which side of the corner the upper surface is on
        along_upper = np.array([math.cos(upper), math.sin(upper)])
        foot = corner + height * np.array([-math.sin(upper), math.cos(upper)])
        along_base = np.array([math.cos(base), math.sin(base)])
        poly = [corner - side * 0.1 * along_upper, corner, foot, foot + side * 0.1 * along_base]
        z = np.full(n, np.inf)
        for a, b in zip(poly[:-1], poly[1:], strict=True):
            if abs(b[0] - a[0]) < 1e-15:
                continue
            on = (ys >= min(a[0], b[0])) & (ys <= max(a[0], b[0]))
            z[on] = np.minimum(z[on], a[1] + (ys[on] - a[0]) / (b[0] - a[0]) * (b[1] - a[1]))
        z += rng.normal(0.0, noise, n)
        wild = rng.random(n) < outliers
        z[wild] += rng.uniform(-5e-3, 5e-3, int(wild.sum()))
        z[(rng.random(n) < dropouts) | ~np.isfinite(z)] = np.nan
        profiles[k, :, 0] = np.where(np.isfinite(z), ys, np.nan)
        profiles[k, :, 1] = z
        truth[k] = [corner[0], corner[1], base]
    return profiles, truth


@pytest.mark.parametrize("n_points, fov, seed", [(2048, 0.04, 1), (640, 0.025, 2)])
def test_no_silent_error_on_tilted_steps(n_points, fov, seed):
    # the project's two sensors (tests/test_features_accuracy.py): 19.5 and 39 um spacing
    profiles, truth = step_profiles(np.random.default_rng(seed), 1500, n_points, fov=fov)
    batch = extract_batch(profiles, "step")
    error = np.linalg.norm(batch.values[:, :2] - truth[:, :2], axis=1)
    ok = batch.ok
    # availability: the rest must say why (on this harsher geometry 0.3-1.2 % of the 640-point
    # profiles fail the residual gate, honestly flagged)
    assert ok.mean() >= 0.98, set(r for r in batch.reason if r)
    assert all(batch.reason[i] for i in np.flatnonzero(~ok))
    silent = np.flatnonzero(ok & (error > SILENT))
    assert silent.size == 0, f"{silent.size} profiles ok with pivot errors {np.sort(error[silent])[-5:]} m"
    assert math.sqrt(np.mean(error[ok] ** 2)) <= 2e-5
    angle = np.degrees(batch.values[ok, 2] - truth[ok, 2])
    assert math.sqrt(np.mean(angle**2)) <= 0.05
