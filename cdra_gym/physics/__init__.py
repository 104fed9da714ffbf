"""The CDRA plant: parameters, kinematics and the pymunk simulation. No gymnasium import."""

from cdra_gym.physics.kinematics import (
    COUPLING,
    absolute_angles,
    forward_kinematics,
    gravity_torques,
    holding_pulley_angles,
    inverse_kinematics,
    jacobian,
    joint_positions,
    pulley_positions,
)
from cdra_gym.physics.params import ArmParams
from cdra_gym.physics.sim import ArmSim, ArmState

__all__ = [
    "COUPLING",
    "ArmParams",
    "ArmSim",
    "ArmState",
    "absolute_angles",
    "forward_kinematics",
    "gravity_torques",
    "holding_pulley_angles",
    "inverse_kinematics",
    "jacobian",
    "joint_positions",
    "pulley_positions",
]
