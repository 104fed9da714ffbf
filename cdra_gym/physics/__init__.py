"""The CDRA plant: parameters, kinematics and the pymunk simulation. No gymnasium import."""

from cdra_gym.physics.actuation import (
    ACTION_MODES,
    DEFAULT_ACCEL_LIMIT,
    action_for,
    check_action_mode,
    pulley_move,
    pulley_targets,
    realised_pulley_angles,
)
from cdra_gym.physics.kinematics import (
    COUPLING,
    JOINTS,
    absolute_angles,
    forward_kinematics,
    gravity_torques,
    holding_pulley_angles,
    inverse_kinematics,
    jacobian,
    joint_positions,
    path_holding_angles,
    pulley_positions,
    reach_residuals,
)
from cdra_gym.physics.params import ArmParams
from cdra_gym.physics.plant import Plant

from cdra_gym.physics.sim import ArmSim, ArmState  # isort: skip -- batch imports sim
from cdra_gym.physics.batch import ArmBatch  # isort: skip

__all__ = [
    "ACTION_MODES",
    "COUPLING",
    "JOINTS",
    "DEFAULT_ACCEL_LIMIT",
    "ArmBatch",
    "ArmParams",
    "ArmSim",
    "ArmState",
    "Plant",
    "absolute_angles",
    "action_for",
    "check_action_mode",
    "forward_kinematics",
    "gravity_torques",
    "holding_pulley_angles",
    "inverse_kinematics",
    "reach_residuals",
    "jacobian",
    "joint_positions",
    "path_holding_angles",
    "pulley_move",
    "pulley_positions",
    "pulley_targets",
    "realised_pulley_angles",
]
