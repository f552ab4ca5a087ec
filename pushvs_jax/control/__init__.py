"""Controller: image state in, object and robot commands out (no camera, no metres)."""

from .conditions import ANALYTIC_MODELS as ANALYTIC_MODELS
from .conditions import AnalyticModel as AnalyticModel
from .conditions import ConditionMargins as ConditionMargins
from .conditions import angular_speed_margin as angular_speed_margin
from .conditions import angular_speed_margin_bar as angular_speed_margin_bar
from .conditions import closed_loop as closed_loop
from .conditions import condition_margins as condition_margins
from .conditions import decay_rate_gap as decay_rate_gap
from .conditions import eigenvalues as eigenvalues
from .conditions import linearised_matrix as linearised_matrix
from .conditions import lyapunov as lyapunov
from .conditions import lyapunov_paper as lyapunov_paper
from .conditions import lyapunov_paper_rate as lyapunov_paper_rate
from .conditions import lyapunov_rate as lyapunov_rate
from .conditions import plant_scales as plant_scales
from .contacts import OffsetCandidates as OffsetCandidates
from .contacts import PushingPoints as PushingPoints
from .contacts import box_direction_intervals as box_direction_intervals
from .contacts import box_polygon as box_polygon
from .contacts import cone_margin as cone_margin
from .contacts import cone_margins as cone_margins
from .contacts import edge_normals as edge_normals
from .contacts import face_direction_intervals as face_direction_intervals
from .contacts import offset_candidates as offset_candidates
from .contacts import pushing_points as pushing_points
from .contacts import rear_contact as rear_contact
from .contacts import regular_polygon as regular_polygon
from .direction import DirectionChoice as DirectionChoice
from .direction import GridConstraint as GridConstraint
from .direction import choose_direction as choose_direction
from .direction import choose_face_direction as choose_face_direction
from .direction import face_normal_directions as face_normal_directions
from .direction import lyapunov_form as lyapunov_form
from .direction import lyapunov_value as lyapunov_value
from .gains import PAPER_GAINS as PAPER_GAINS
from .gains import Gains as Gains
from .gains import default_gains as default_gains
from .gains import gains_scalars as gains_scalars
from .gains import validate_gains as validate_gains
from .law import contact_keeping_speeds as contact_keeping_speeds
from .law import limit_curvature as limit_curvature
from .law import object_command as object_command
from .law import pivot_estimate as pivot_estimate
from .law import pushing_point_velocities as pushing_point_velocities
from .law import reference_point_state as reference_point_state
from .law import robot_speeds as robot_speeds
from .law import robot_turn_rates as robot_turn_rates
from .law import update_pivot_estimate as update_pivot_estimate
from .selection import PairMargins as PairMargins
from .selection import PushingChoice as PushingChoice
from .selection import choose_pushing as choose_pushing
from .selection import pair_margins as pair_margins

__all__ = [
    "ANALYTIC_MODELS",
    "PAPER_GAINS",
    "AnalyticModel",
    "ConditionMargins",
    "DirectionChoice",
    "Gains",
    "GridConstraint",
    "OffsetCandidates",
    "PairMargins",
    "PushingChoice",
    "PushingPoints",
    "angular_speed_margin",
    "angular_speed_margin_bar",
    "box_direction_intervals",
    "box_polygon",
    "choose_direction",
    "choose_face_direction",
    "choose_pushing",
    "closed_loop",
    "condition_margins",
    "cone_margin",
    "cone_margins",
    "contact_keeping_speeds",
    "decay_rate_gap",
    "default_gains",
    "edge_normals",
    "eigenvalues",
    "face_direction_intervals",
    "face_normal_directions",
    "gains_scalars",
    "limit_curvature",
    "linearised_matrix",
    "lyapunov",
    "lyapunov_form",
    "lyapunov_paper",
    "lyapunov_paper_rate",
    "lyapunov_rate",
    "lyapunov_value",
    "object_command",
    "offset_candidates",
    "pair_margins",
    "pivot_estimate",
    "plant_scales",
    "pushing_point_velocities",
    "pushing_points",
    "rear_contact",
    "reference_point_state",
    "regular_polygon",
    "robot_speeds",
    "robot_turn_rates",
    "update_pivot_estimate",
    "validate_gains",
]
