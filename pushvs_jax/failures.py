"""Failure codes of a rollout: one enum, readable names, shared by every plant."""

from __future__ import annotations

import enum


class Failure(enum.IntEnum):
    """Why a rollout did not converge (NONE: it converged).

    When several happen in the same camera frame, the lowest non-zero code
    below NOT_CONVERGED wins (the order of this enum).
    """

    NONE = 0
    NUMERICAL = 1  # NaN or inf in the state or the commands
    NO_FEASIBLE_PUSHING_POINTS = 2  # no direction with both contacts inside their friction cones
    OUT_OF_VIEW = 3  # a feature of the object or a robot marker left the image
    VISION_DEGENERATE = 4  # no usable rectification for longer than the grace time
    FORWARD_MOTION = 5  # condition (21) violated: v < 0 commanded (the object would have to back up)
    CONTACT_LOST = 6  # a robot would have to pull (speed < 0), or its contact slid off the face
    ANGULAR_SPEED = 7  # condition (23) violated (terminal only with control.strict_angular_speed)
    NOT_CONVERGED = 8  # no failure, but not converged within the horizon
    # MJX plant only
    SLIDING = 9  # the object slid sideways off the non-holonomic model
    PENETRATION = 10  # robot-object penetration beyond tolerance
    TIPPED = 11  # the object tipped over

    @classmethod
    def names(cls) -> list[str]:
        return [m.name.lower() for m in sorted(cls, key=int)]


FAILURE_NAMES = Failure.names()
