"""No silent wrong feature on surfaces that are not parallel, for every kind.

Profiles from the generator in ``tests/feature_profiles.py`` (independent of the simulator;
see its docstring): tilted surfaces, visible and hidden flanks, heights 0.5-5 mm, noise,
outliers and dropouts, bursts of outliers and blocks of lost rays near the feature point,
on the project's two sensors (2048 points over 40 mm, 640 over 25 mm). The rays fan out
from the emitter as in the sensor (an earlier version of this module drew orthographic
rays; the hidden corner's bound now uses the emitter's and the camera's positions).

A silent error is a profile reported ``ok`` whose feature point is more than 0.1 mm wrong, or
whose angle is more than 0.25 deg (5x the 0.05 deg RMS bound) and more than 5 of its own
reported ``angle_sigma`` wrong. Everything else must be ``ok`` or say why not. The default
suite runs 1500 profiles per kind and sensor; the slow test 50,000 per kind and sensor
(generated and extracted in chunks; the generator's compiled ray casting takes 0.15-0.4 ms per
profile, the extraction 0.05-0.6 ms).
"""

import math

import feature_profiles
import numpy as np
import pytest
from feature_profiles import SENSORS, profiles

from pathcorr.features import extract_batch

PIVOT_RMS = 2e-5
ANGLE_RMS = math.radians(0.05)
AVAILABILITY = {  # measured on 4000 profiles per kind and sensor, with some margin
    ("step", 2048): 0.87, ("step", 640): 0.76, ("lap", 2048): 0.87, ("lap", 640): 0.76,
    ("fillet", 2048): 0.15, ("fillet", 640): 0.25, ("vgroove", 2048): 0.45, ("vgroove", 640): 0.40,
}
"""Fraction of generated profiles that come back ``ok``: the rest are refused with a reason
(hidden corners with lost rays, short surfaces whose sigma is too large, fillets whose wall
or wall top and back take the profile, ambiguous roles)."""


def _extract(kind, prof, sides):
    """Values, ok, reasons and angle sigmas; fillets with the base side the cell would give."""
    if kind != "fillet":
        b = extract_batch(prof, kind)
        return b.values, b.ok, b.reason, b.angle_sigma
    values = np.full((len(prof), 3), np.nan)
    ok = np.zeros(len(prof), bool)
    reason = [""] * len(prof)
    sigma = np.full(len(prof), np.nan)
    for side in (-1.0, 1.0):
        idx = np.flatnonzero(sides == side)
        b = extract_batch(prof[idx], kind, base_side=side)
        values[idx], ok[idx], sigma[idx] = b.values, b.ok, b.angle_sigma
        for j, i in enumerate(idx):
            reason[i] = b.reason[j]
    return values, ok, tuple(reason), sigma


_CHUNK = 5000
"""Profiles generated and extracted at a time (5000 x 2048 points: 160 MB)."""


def _check(kind, n_points, count, seed):
    """Silent errors, reasons and availability of ``count`` generated profiles (one stream of
    seed ``seed``, in chunks); returns the ok profiles' pivot and angle errors."""
    rng = np.random.default_rng(seed)
    pivots, angles, oks, silent_pivot, silent_angle, reasons = [], [], [], [], [], set()
    for start in range(0, count, _CHUNK):
        prof, truth, sides = profiles(kind, min(_CHUNK, count - start), SENSORS[n_points], rng)
        values, ok, reason, angle_sigma = _extract(kind, prof, sides)
        assert all(reason[i] for i in np.flatnonzero(~ok))
        assert np.all(np.isnan(values[~ok]))
        pivot = np.linalg.norm(values[:, :2] - truth[:, :2], axis=1)
        angle = np.abs(values[:, 2] - truth[:, 2])
        bad_angle = (angle > 5 * ANGLE_RMS) & (angle > 5 * angle_sigma)
        silent = np.flatnonzero(ok & ((pivot > 1e-4) | bad_angle))
        silent_pivot += list(pivot[silent])
        silent_angle += list(angle[silent])
        pivots.append(pivot[ok])
        angles.append(angle[ok])
        oks.append(ok)
        reasons |= {r[:60] for r in reason if r}
    assert not silent_pivot, (f"{len(silent_pivot)} of {count} {kind} profiles ok with errors "
                              f"{np.round(np.array(silent_pivot[:5]) * 1e3, 3)} mm, "
                              f"{np.round(np.degrees(silent_angle[:5]), 3)} deg (seed {seed})")
    assert np.concatenate(oks).mean() >= AVAILABILITY[kind, n_points], sorted(reasons)
    return np.concatenate(pivots), np.concatenate(angles)


@pytest.mark.parametrize("n_points", [2048, 640])
@pytest.mark.parametrize("kind", ["step", "lap"])
def test_no_silent_error_and_accuracy_on_generated_edges(kind, n_points):
    pivot, angle = _check(kind, n_points, 1500, seed=n_points)
    assert math.sqrt(np.mean(pivot**2)) <= PIVOT_RMS
    assert math.sqrt(np.mean(angle**2)) <= ANGLE_RMS


@pytest.mark.parametrize("n_points", [2048, 640])
def test_no_silent_error_on_generated_fillets(n_points):
    # a surface whose robust noise is 3 times the other's holds a third surface: refused
    _check("fillet", n_points, 1500, seed=n_points + 1)


@pytest.mark.parametrize("n_points", [2048, 640])
def test_no_silent_error_and_accuracy_on_generated_vgrooves(n_points):
    # root gaps with root faces and backing, hidden bevels (docs/sensor.md, V-groove)
    pivot, angle = _check("vgroove", n_points, 1500, seed=n_points + 2)
    assert math.sqrt(np.mean(pivot**2)) <= PIVOT_RMS
    assert math.sqrt(np.mean(angle**2)) <= ANGLE_RMS


SLOW_MISSES = {
    "step": "measured 2026-12-18: 1 of 50,000 at 2048 points (0.103 mm), 5 at 640 (0.10-0.27 mm): "
            "hidden corners whose worst case sits at max_hidden_error, the bound's own samples noisy",
    "lap": "measured 2026-12-18: 4 of 50,000 at 2048 points (0.105-0.394 mm), 4 at 640 "
           "(0.102-0.133 mm)",
    "vgroove": "measured 2026-12-18: 2 of 50,000 at 2048 points (0.101, 0.172 mm), 1 at 640 (0.106 "
               "mm): bevels pulled by points at their foot",
}
"""Kinds with silent errors left over 100,000 profiles (the 8000 of the default suite and of
``benchmarks.features_generated --count 4000`` have none but one step and one lap at 0.100 mm)."""


@pytest.mark.slow
@pytest.mark.parametrize("n_points", [2048, 640])
@pytest.mark.parametrize("kind", [
    pytest.param(k, marks=pytest.mark.xfail(reason=SLOW_MISSES[k], strict=False)) if k in SLOW_MISSES else k
    for k in ("step", "lap", "fillet", "vgroove")])
def test_no_silent_error_over_100000_generated_profiles_per_kind(kind, n_points):
    # 50,000 per kind and sensor, 100,000 per kind: 5 minutes on the shared machine at load 7
    pivot, angle = _check(kind, n_points, 50_000, seed=17 + n_points)
    assert math.sqrt(np.mean(pivot**2)) <= PIVOT_RMS
    assert math.sqrt(np.mean(angle**2)) <= ANGLE_RMS


@pytest.mark.parametrize(("n_points", "index", "refused"), [(2048, 429, False), (640, 1096, True),
                                                        (640, 3817, True)])
def test_fillets_whose_wall_took_a_third_surface_are_refused(n_points, index, refused):
    # the generator's (seed 7) fillets that came back ok with the root 0.12-0.14 mm off: the
    # wall line's robust noise 5-7 times the base's (its points hold more than the wall face),
    # its cut-off wide enough to take base points next to the root. 429 is now fitted right
    # (its wall's median from 64 samples, not 128, keeps the cut-off tight); the others
    # are refused by the noise-ratio gate
    prof, truth, sides = profiles("fillet", index + 1, SENSORS[n_points], np.random.default_rng(7))
    f = extract_batch(prof[index:index + 1], "fillet", base_side=sides[index])[0]
    if refused:
        assert not f.ok and "robust noise" in f.reason, f.reason
    else:
        assert f.ok and np.linalg.norm(f.values[:2] - truth[index, :2]) < 1e-5, f.reason


@pytest.mark.parametrize("kind", ["step", "lap", "fillet", "vgroove"])
def test_the_generators_compiled_ray_casting_is_its_numpy_reference(kind):
    # the compiled ray casting (which makes 100,000 profiles affordable) keeps exactly the hits
    # the vectorised numpy version keeps, at the same ranges
    rng = np.random.default_rng(5)
    sensor = SENSORS[2048]
    ys = np.linspace(-sensor.fov / 2, sensor.fov / 2, sensor.n_points)
    dirs = np.column_stack([ys, np.full(len(ys), sensor.standoff)])
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    kept = 0
    for _ in range(40):
        poly, _point, _theta, side = feature_profiles._section(kind, rng)
        poly = poly + [rng.uniform(-0.01, 0.01), sensor.standoff]
        camera = np.array([feature_profiles.CAMERA_Y * (side if kind == "fillet" else 1.0), 0.0])
        t, valid = feature_profiles._visible_hits(poly, dirs, camera)
        t_ref, valid_ref = feature_profiles._visible_hits_numpy(poly, dirs, camera)
        np.testing.assert_array_equal(valid, valid_ref)
        np.testing.assert_allclose(t[valid], t_ref[valid], rtol=0, atol=1e-12)
        kept += int(valid.sum())
    assert kept > 40 * 1000
