"""What a correction point's feature extraction knows from its cell and its profile does not.

Every place that extracts a correction point's feature (the pipeline's runs, the station's
training, the feature-noise characterisation, the cell check) passes these, so that the
noise characterised and the views checked are those of the extraction that runs.
"""

from __future__ import annotations

import numpy as np

from pathcorr.cell.model import Cell


def section_kind(cell: Cell, i: int) -> tuple[str, dict]:
    """The section kind of correction point ``i``'s feature and its parameters (m, rad)."""
    feature = cell.workobject.feature(cell.measurement.points[i].feature)
    return feature.section.kind, dict(feature.section.params)


def extraction_params(cell: Cell, i: int) -> dict[str, float]:
    """The extraction parameters point ``i``'s cell knows and its profile does not: the
    camera's position in the laser plane (step, lap: bounds a hidden corner) and the side of
    the root the base plate lies on in the profile at the nominal pose (fillet: a T-joint's
    two inside corners look alike; 0 when the base runs nearly along the optical axis)."""
    kind, params = section_kind(cell, i)
    if kind in ("step", "lap"):
        return {"camera_y": cell.sensor.spec.camera_baseline}
    if kind != "fillet":
        return {}
    p = cell.measurement.points[i]
    T_wobj_sensor = p.T_wobj_tcp @ np.linalg.inv(cell.sensor.T_sensor_tcp)
    R_sensor_feature = (np.linalg.inv(T_wobj_sensor) @ p.T_wobj_feature)[:3, :3]
    across = R_sensor_feature[1, 1] * params.get("side", 1.0)  # profile y of the base's direction
    return {"base_side": float(np.sign(across)) if abs(across) > 0.3 else 0.0}
