"""Errors raised on bad input. Each message names the problem; nothing is half-applied."""


class MotionControlError(ValueError):
    """Base class for every refusal of bad input in motion_control."""


class ModelError(MotionControlError):
    """The robot model cannot be built as asked (unknown robot, joint or frame; bad URDF)."""


class GainError(MotionControlError):
    """A gain set is malformed: wrong length, non-finite, not positive definite, unstable."""


class UnknownLawError(MotionControlError):
    """The controller name is not in the law registry."""


class StateError(MotionControlError):
    """A measured state is malformed or non-finite."""


class TrajectoryError(MotionControlError):
    """A trajectory is malformed; it is rejected whole."""


class JointNamesError(TrajectoryError):
    """A trajectory's joint names: none, duplicated, or not the controller's
    (FollowJointTrajectory's INVALID_JOINTS)."""


class PastTrajectoryError(TrajectoryError):
    """Every point of a trajectory lies in the past (with a stamp: FollowJointTrajectory's
    OLD_HEADER_TIMESTAMP)."""


class SettingsError(MotionControlError):
    """A parameter value of the wrong type or meaning."""
