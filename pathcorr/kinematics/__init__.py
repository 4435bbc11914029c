"""Kinematics of serial robots: pinocchio models from URDF files or OPW parameters
(:mod:`.opw`), forward kinematics, Jacobians, inverse kinematics and perturbed "true" robots
(:mod:`.robot`). SI units: m, rad.
"""
