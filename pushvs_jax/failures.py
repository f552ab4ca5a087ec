"""Failure codes of a rollout: one enum, a message per code, one priority rule, shared by every plant."""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp


def code_names(cls: type[enum.IntEnum]) -> list[str]:
    """The lower-case names of an integer code enum, index = code (FAILURE_NAMES, OUTCOME_NAMES, ...)."""
    return [m.name.lower() for m in sorted(cls, key=int)]


class Failure(enum.IntEnum):
    """Why a rollout did not converge (NONE: it converged).

    When several happen in the same camera frame, the lowest non-zero code
    below NOT_CONVERGED wins (the order of this enum; ``first_failure``).  The
    MJX plant ranks its own physical failures by cause instead
    (``MJX_PRIORITY``).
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

    @property
    def message(self) -> str:
        """A sentence saying what happened."""
        return MESSAGES[self]

    @classmethod
    def names(cls) -> list[str]:
        return code_names(cls)


MESSAGES = {
    Failure.NONE: "converged",
    Failure.NUMERICAL: "NaN or inf in the state or the commands",
    Failure.NO_FEASIBLE_PUSHING_POINTS: "no motion direction with both contacts inside their friction cones",
    Failure.OUT_OF_VIEW: "a feature of the object or a robot marker left the image",
    Failure.VISION_DEGENERATE: "no usable rectification for longer than the grace time",
    Failure.FORWARD_MOTION: "condition (21) violated: the law commanded v < 0",
    Failure.CONTACT_LOST: "a robot lost contact (it had to pull, or its contact left the face)",
    Failure.ANGULAR_SPEED: "condition (23) violated: |omega| > v / r",
    Failure.NOT_CONVERGED: "not converged within the horizon",
    Failure.SLIDING: "the object slid sideways off the non-holonomic model",
    Failure.PENETRATION: "robot-object penetration beyond tolerance",
    Failure.TIPPED: "the object tipped over",
}

FAILURE_NAMES = Failure.names()


class Outcome(enum.IntEnum):
    """How a rollout ended, graded as a user would on a real robot (ground truth judges, it never steers).

    CONVERGED: the true final pose is within the user's tolerance (``convergence.pos_tol_m``, ``ori_tol_deg``),
    after the controller's own stop, at the horizon, or where the rollout ended.  STOPPED_OUTSIDE_TOLERANCE: the
    controller stopped by itself, outside the tolerance.  FAILED: anything else (a terminal failure, or the
    horizon reached outside the tolerance: ``Failure.NOT_CONVERGED``).
    """

    CONVERGED = 0
    STOPPED_OUTSIDE_TOLERANCE = 1
    FAILED = 2

    @classmethod
    def names(cls) -> list[str]:
        return code_names(cls)


class Phase(enum.IntEnum):
    """Where a failed rollout failed: NONE (it did not fail), EARLY, or ENDGAME (the object within
    ``convergence.endgame_m`` of the target when it failed)."""

    NONE = 0
    EARLY = 1
    ENDGAME = 2

    @classmethod
    def names(cls) -> list[str]:
        return code_names(cls)


OUTCOME_NAMES = Outcome.names()
PHASE_NAMES = Phase.names()

# The MJX plant's own order: a tipped or penetrated box also slides and loses its contacts in the same
# frame, so the cause is reported before its consequences (NUMERICAL first as everywhere).  These codes
# are the plant's alone and never compete with the loop's (the plant's code is applied after the loop's).
MJX_PRIORITY = (Failure.NUMERICAL, Failure.TIPPED, Failure.PENETRATION, Failure.SLIDING, Failure.CONTACT_LOST)


def first_failure(events: Mapping[Failure, jax.Array], priority: Sequence[Failure] | None = None) -> jax.Array:
    """The code of the first event that happened, ``Failure.NONE`` (int32) if none did.

    Args:
      events: {code: boolean scalar}: which failures happened in this frame.
      priority: the order in which they win; None: the lowest code wins (the rule of ``Failure``).

    Returns:
      An int32 scalar code.
    """
    order = sorted(events, key=int) if priority is None else list(priority)
    if sorted(order, key=int) != sorted(events, key=int):
        raise ValueError(f"priority {[f.name for f in order]} must list exactly the events {[f.name for f in events]}")
    happened = jnp.stack([jnp.asarray(events[f]) for f in order])
    codes = jnp.array([int(f) for f in order], jnp.int32)
    return jnp.where(jnp.any(happened), codes[jnp.argmax(happened)], jnp.int32(Failure.NONE))
