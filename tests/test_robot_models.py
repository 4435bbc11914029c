"""The project's own test robots (tests/data/*.urdf) against independent truths.

Truths: pathcorr's OPW-built pinocchio model of the same published figures (a different
construction: joint frames turned by the offsets, no URDF), the closed-form position of
``tool0`` at q = 0 written out from the figures, and Brandstötter et al.'s forward
kinematics equations (``test_robot.opw_reference_fk``).
"""

from __future__ import annotations

import numpy as np
import pytest
from robot_models import FIGURES, NAMES, opw_parameters, urdf_path, urdf_text, write_all
from test_robot import opw_reference_fk

from pathcorr.geometry import rot_y
from pathcorr.kinematics.robot import Robot


@pytest.fixture(scope="module", params=NAMES)
def name(request) -> str:
    return request.param


def test_committed_urdfs_are_the_generators_output(name, tmp_path):
    assert urdf_path(name).read_text() == urdf_text(name), \
        f"{urdf_path(name)} is stale: run `python tests/robot_models.py`"
    (written,) = [p for p in write_all(tmp_path) if p.name == urdf_path(name).name]
    assert written.read_text() == urdf_path(name).read_text()


def test_urdf_equals_the_opw_model_of_the_same_figures(name):
    urdf = Robot.from_urdf(urdf_path(name))
    opw = Robot.from_opw(opw_parameters(name), name=name)
    assert (urdf.name, urdf.tip_frame, urdf.nq) == (name, "tool0", 6)
    np.testing.assert_allclose(urdf.lower, opw.lower, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(urdf.upper, opw.upper, rtol=0.0, atol=1e-9)
    Q = urdf.random_q(np.random.default_rng(20), 300)
    np.testing.assert_allclose(urdf.fk_batch(Q), opw.fk_batch(Q), rtol=0.0, atol=1e-9)
    for q in Q[:20]:  # and the Jacobians, which see the joint axes directly
        np.testing.assert_allclose(urdf.jacobian(q), opw.jacobian(q), rtol=0.0, atol=1e-9)


def test_urdf_follows_the_paper_equations(name):
    urdf = Robot.from_urdf(urdf_path(name))
    params = opw_parameters(name)
    for q in urdf.random_q(np.random.default_rng(21), 100):
        np.testing.assert_allclose(urdf.fk(q), opw_reference_fk(params, q)[1], rtol=0.0, atol=1e-9)


def test_tool0_at_zero_is_the_closed_form_of_the_figures(name):
    """At q = 0 the arm is stretched forward (KUKA: A2 = 0 is the upper arm horizontal; ABB,
    Staubli: the forearm horizontal above a vertical upper arm), ``tool0`` z pointing along x."""
    L = FIGURES[name]["lengths_m"]
    if name.startswith("kuka"):
        want = [L["a1"] + L["c2"] + L["c3"] + L["c4"], L["b"], L["c1"] - L["a2"]]
    else:
        want = [L["a1"] + L["c3"] + L["c4"], L["b"], L["c1"] + L["c2"] - L["a2"]]
    T = Robot.from_urdf(urdf_path(name)).fk(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], want, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(T[:3, :3], rot_y(np.pi / 2), rtol=0.0, atol=1e-9)


def test_published_reference_positions():
    """Figures quoted independently of the OPW form (FACTS.md; ABB's IRB 2400 drawing)."""
    np.testing.assert_allclose(Robot.from_urdf(urdf_path("kuka_kr16_2")).fk(np.zeros(6))[:3, 3],
                               [1.768, 0.0, 0.640], atol=1e-9)
    np.testing.assert_allclose(Robot.from_urdf(urdf_path("abb_irb2400")).fk(np.zeros(6))[:3, 3],
                               [0.940, 0.0, 1.455], atol=1e-9)
