"""Kinematics and dynamics of the Stewart platform: a leaf that imports only numpy.

(The optional compiled FK kernel imports numba lazily; the pure-numpy path is the reference.)
"""

from motiond.kinematics.rotation import (
    angles_from_matrix,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_rates_from_omega,
    rotation_matrix,
    skew,
)
from motiond.kinematics.stewart import (
    Geometry,
    LegState,
    actuator_accelerations,
    actuator_velocities,
    circle_joints,
    condition_number,
    inverse_kinematics,
    jacobian,
    jacobian_ddot,
    jacobian_dot,
    leg_state,
    platform_acceleration,
    pose_jacobian,
    singular_values,
    thesis_joint_angles,
    twist_from_actuator_velocities,
)

__all__ = [
    "Geometry",
    "LegState",
    "actuator_accelerations",
    "actuator_velocities",
    "angles_from_matrix",
    "circle_joints",
    "condition_number",
    "euler_rate_matrix",
    "euler_rate_matrix_dot",
    "euler_rates_from_omega",
    "inverse_kinematics",
    "jacobian",
    "jacobian_ddot",
    "jacobian_dot",
    "leg_state",
    "platform_acceleration",
    "pose_jacobian",
    "rotation_matrix",
    "singular_values",
    "skew",
    "thesis_joint_angles",
    "twist_from_actuator_velocities",
]
