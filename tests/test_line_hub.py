"""A line server's re-find steps over the pure session layer, on a trained measurement station.

Truths: the station estimate computed directly from the same re-find values
(:func:`pathcorr.line.station_run.solve_station`, no wire: statuses, pose and every table row to
float32 precision), the re-find rows of the line file (a found point's displacement along
them), and the protocol's documented rules (docs/protocol.md, "Lines").
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_interface_session import SessionLink

from pathcorr.geometry import correction_to_mm_deg
from pathcorr.interface import line_messages as lm
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, RequestFailed
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.line_hub import LineHub
from pathcorr.interface.line_session import LineSession
from pathcorr.line.loader import load_line
from pathcorr.line.station_run import carried, solve_station
from pathcorr.simulation.controller import train_station
from pathcorr.simulation.line_robot_sim import send_refinds
from pathcorr.simulation.line_world import LineSensor
from pathcorr.simulation.robot_sim import measurement_run
from pathcorr.simulation.runs import plan_measurement

SEED = 5
WO = "WB-2001"


def client(hub: LineHub, name: str) -> Client:
    c = Client(SessionLink(LineSession(hub)), reply_timeout=0.01, retransmissions=0, busy_give_up=0.0)
    c.hello(name)
    return c


@pytest.fixture(scope="module")
def served():
    """A line hub whose measurement station is trained, with one work object measured over the wire."""
    line = load_line()
    sensor = LineSensor(line, SEED)
    hub = LineHub(line, train_station(line.cell, sensor))
    meas = client(hub, "meas")
    meas.select(line.cell.name, "measure")
    status, _ = measurement_run(meas, line.cell, plan_measurement(line.cell), WO, 0, wait=5.0)
    assert status.run_state == m.RunState.READY
    return line, hub, sensor.world


def direct(hub: LineHub, station, z: np.ndarray):
    """The station's estimate and tables computed without the wire from the re-find values ``z``."""
    measured = hub.measured[WO].result
    return solve_station(station, carried(hub.line, station, measured), hub.refind_sets[station.name], z,
                         hub.measurement.station.planning(), hub.settings)


def wire_z(station, hub: LineHub, z: np.ndarray) -> np.ndarray:
    """``z`` as it arrives: its found points rounded to float32 mm, projected on the rows again."""
    rs = hub.refind_sets[station.name]
    out = np.full_like(z, np.nan)
    for j in range(len(z)):
        k = rs.n_rows[j]
        if np.all(np.isfinite(z[j, :k])):
            p = np.float32((rs.p_wobj[j] + rs.axes[j, :k].T @ z[j, :k]) * 1e3).astype(float) * 1e-3
            out[j, :k] = rs.axes[j, :k] @ (p - rs.p_wobj[j])
    return out


@pytest.mark.slow
def test_refinds_over_the_wire_give_the_direct_estimate_and_flag_an_outlier(served):
    line, hub, world = served
    st = line.station("sealing")
    robot = client(hub, "inspect1")
    z = world.refinds(st, WO)
    send_refinds(robot, line, st, z, WO)
    clean = robot.station(st.name, WO)
    assert clean.state == m.RunState.READY and {r.status for r in clean.refinds} == {lm.RefindStatus.FOUND}
    # a gross error twice the smallest detectable one, on that re-find: the station drops a
    # re-find (with 8 rows for 6 DOFs not always the wrong one: the direct solve says which)
    j = int(np.argmin([r.detectable_mm for r in clean.refinds]))
    bad = z.copy()
    bad[j, 0] += 2 * clean.refinds[j].detectable_mm * 1e-3
    send_refinds(robot, line, st, bad, WO)
    reply = robot.station(st.name, WO)
    est, tables = direct(hub, st, wire_z(st, hub, bad))
    assert est.status.count("outlier") == 1
    names = {"ok": "FOUND", "outlier": "OUTLIER"}
    assert [r.status.name for r in reply.refinds] == [names[s] for s in est.status]
    np.testing.assert_allclose(reply.pose_mm_deg, correction_to_mm_deg(est.theta), atol=1e-4)
    for robot_name, program in (("inspect1", "inspect"), ("clean1", "clean")):
        other = client(hub, robot_name)
        other.select(st.name, program)
        rows = other.corrections(robot_name, program, WO).rows
        table = tables[program]
        assert [r.status.name.lower() for r in rows] == list(table.statuses)
        np.testing.assert_allclose([r.correction_mm_deg for r in rows],
                                   [correction_to_mm_deg(c) for c in table.corrections], atol=2e-4)


@pytest.mark.slow
def test_an_open_refind_step_outlives_its_session_and_refuses_what_is_missing(served):
    line, hub, world = served
    st = line.station("respot")
    rs = hub.refind_sets[st.name]
    z = world.refinds(st, WO)
    first = client(hub, "weld1")
    first.refind_begin(st.name, WO)
    for j in range(3):
        first.refind(rs.p_wobj[j] * 1e3 + rs.axes[j, 0] * z[j, 0] * 1e3, j + 1)
    far = rs.p_wobj[3] * 1e3 + np.array([100.0, 0.0, 0.0])  # 100 mm off: a wrong frame
    with pytest.raises(RequestFailed) as info:
        first.refind(far, 4)
    assert info.value.code == ErrorCode.BAD_FIELD and "100 mm from nominal" in str(info.value)
    first.link.close()  # the robot's connection ends: the step stays open without an owner
    second = client(hub, "weld1")
    second.refind_begin(st.name, WO)  # continues with T1..T3
    with pytest.raises(RequestFailed) as info:
        second.refind_end()
    assert info.value.code == ErrorCode.OUT_OF_ORDER and "not reported: T4, T5, T6" in str(info.value)
    with pytest.raises(RequestFailed) as info:
        second.request(lm.Refind(4, "T4", lm.RefindStatus.OUTLIER, (0.0, 0.0, 0.0)))
    assert info.value.code == ErrorCode.BAD_FIELD
    second.refind(None, 0, "T6")  # not found
    for j in (3, 4):
        second.refind(rs.p_wobj[j] * 1e3 + rs.axes[j, 0] * z[j, 0] * 1e3, 0, st.refinds[j].name)
    second.refind_end()
    reply = second.station(st.name, WO)
    z_lost = z.copy()
    z_lost[5] = np.nan
    est, _ = direct(hub, st, wire_z(st, hub, z_lost))
    assert reply.refinds[5].status == lm.RefindStatus.NOT_FOUND and est.status[5] == "failed"
    assert m.dofs_of_mask(reply.unseen) == est.unobservable and "x" in est.unobservable
    np.testing.assert_allclose(reply.sigma_mm_deg, correction_to_mm_deg(np.sqrt(np.diagonal(est.T_cov))),
                               rtol=1e-3)
    assert second.status().state == m.SessionState.READY


@pytest.mark.slow
def test_a_refused_measurement_is_not_carried(served):
    """A measurement run the consistency check refused (``on_mismatch = "refuse"``) is
    NOT_MEASURED down the line, with the check's reason; the line never carries its shape."""
    line, hub, _ = served
    result = hub.measured[WO].result
    mismatch = replace(result.consistency, action="refuse", message="model mismatch: residual scale 3.7x")
    hub._measured(99, "WB-R", replace(result, run_id=99, workobject="WB-R", consistency=mismatch))
    robot = client(hub, "weld1")
    with pytest.raises(RequestFailed) as info:
        robot.refind_begin("respot", "WB-R")
    assert info.value.code == ErrorCode.NOT_MEASURED and "refused (model mismatch" in str(info.value)
    reply = robot.station(line.stations[0].name, "WB-R")
    assert reply.state == m.RunState.FAILED and "refused" in reply.reason
