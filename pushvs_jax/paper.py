"""The paper's experiment in numbers: the one home of every default value.

López-Nicolás, Özgür & Mezouar, "Image-Based Control of Two Mobile Robots for
Object Pushing": three pushes of a 1.0 m x 0.8 m box to the target pose
(0, 0, 0), seen by one fixed, uncalibrated camera.  ``experiments/paper.toml``
writes the same values out; the config schema and ``LoopSettings.paper()`` /
``RolloutParams.paper()`` take their defaults from here.

Plain Python constants: units in the names' comments.
"""

from __future__ import annotations

import math

from .control.gains import PAPER_GAINS

# [run]
BACKEND = "ideal"  # plant: "ideal" | "mjx"
HORIZON_S = 120.0  # s, simulated time per rollout
PLANT_HZ = 50.0  # Hz, plant integration rate
CAMERA_HZ = 10.0  # Hz, camera frame = control rate
RECORD_HZ = 5.0  # Hz, trajectory recording rate
SEED = 0
DTYPE = "float32"

# [camera]: the simulator's camera (the controller never sees these numbers)
CAMERA_EYE = (6.0, -18.0, 10.0)  # m, camera centre
CAMERA_TARGET = (0.0, -4.0, 0.0)  # m, a world point on the optical axis
CAMERA_UP = (0.0, 0.0, 1.0)
CAMERA_FOCAL_PX = 1000.0  # px
CAMERA_WIDTH = 1280  # px
CAMERA_HEIGHT = 960  # px
CAMERA_SKEW = 0.0  # px
CAMERA_K1 = 0.0
CAMERA_K2 = 0.0
NOISE_PX = 0.0  # px, Gaussian pixel noise std

# [object]: the pushed box
BOX_SIZE = (1.0, 0.8, 0.5)  # m: width (body x), depth (body y), height
MU_C = 0.6  # robot-object friction
MU_F = 0.5  # object-floor friction
MASS = 10.0  # kg
FEATURES = "corners"  # "corners" | "corners+midpoints"
SUPPORT = "corners"  # MJX floor friction: at MJX's 4 corner contacts, or "distributed" over the bottom face
SUPPORT_GRID = 8  # points per side of the "distributed" support

# [robots]
ROBOT_RADIUS = 0.15  # m
MARKER_HEIGHT = 0.3  # m
MARKER_SPACING = 0.2  # m
MAX_SPEED = 2.0  # m/s
MAX_TURN_RATE = 3.0  # rad/s
OFFSET_FRACTION = 0.5  # pushing points' lateral offset, fraction of the available half-width
MJX_SPEED_CAP = 0.5  # m/s, the MJX plant's robots' speed cap (quasi-static: inertia stays negligible)

# [gains]: eqs. (17), (18), (28); their home is control.gains (the controller imports nothing of the world)
K_RHO = float(PAPER_GAINS.k_rho)  # 1/s
K_ALPHA = float(PAPER_GAINS.k_alpha)  # 1/s
K_PHI = float(PAPER_GAINS.k_phi)  # 1/s
K_OMEGA = float(PAPER_GAINS.k_omega)  # 1/s
FEEDFORWARD = False

# [rectifier]
RECTIFIER_MODE = "fused"  # "per_frame" | "held" | "fused"
CALIBRATION_VIEWS = 8
FRAME_GATE = 0.2  # |sin theta| a frame needs for per_frame mode
HOLD_GATE = 0.5  # |sin theta| a frame needs to be held or fused

# [control]
PRESET = "paper"
CHOOSE_DIRECTION = True  # eq. (22)
DIRECTION_SET = "any"
FRICTION_CONES = True
K_MIN = 0.8  # bounds of the unknown scale k of (16)
K_MAX = 1.4
EPS_ALPHA = 0.7  # rad, margin of (23) and (25)
STRICT_ANGULAR_SPEED = False
CONE_SAFETY_DEG = 2.0  # deg
MAX_CURVATURE = 0.0  # rad per object size L (0: off)
CONTACT_SPEEDS = "paper"
FEEDFORWARD_RATE = "command"
REFERENCE_POINT = "centroid"
IDEAL_PIVOT = "centroid"
PIVOT_PRIOR = 0.05  # rad
PIVOT_FORGET = 0.97  # per camera frame

# [convergence]
RHO_FRAC = 0.01  # converged when rho < RHO_FRAC * rho_0 ...
PHI_DEG = 0.5  # ... and |phi| < PHI_DEG (deg)
PHI_TOL = PHI_DEG * math.pi / 180  # rad
DEGENERATE_GRACE_S = 2.0  # s
CONTACT_LOSS_S = 0.5  # s: "strict" contacts: how long a robot may be asked to pull
# The controller's own stop rule, on its image state (ground truth never stops the robots) ...
STOP = "image"  # "image" | "ground_truth" (the earlier evaluation: the true pose stops the robots)
STOP_RHO = (
    0.04  # units of L: the robots stop when rho_bar < STOP_RHO (k_min * POS_TOL_M / 1 m: rho < 5 cm for any k >= k_min) ...
)
STOP_PHI_DEG = 1.0  # deg ... and |phi_bar| < STOP_PHI_DEG ...
STOP_HOLD_S = 1.0  # s ... for this long
STOP_RHO_MIN = 0.01  # units of L: ... or when rho_bar < STOP_RHO_MIN for as long, whatever phi_bar (alpha is undefined at 0)
# ... and the user's grade of where the object ended (ground truth judges, after the stop or at the horizon)
POS_TOL_M = 0.05  # m
ORI_TOL_DEG = 2.0  # deg
ENDGAME_M = 0.5  # m: a failure within this distance of the target is an "endgame" failure
# Contacts: "regain" = a robot asked to pull backs off and pushes again; "strict" = the paper's reading
CONTACT_SEMANTICS = "regain"
MAX_GAP_M = 0.1  # m: "regain": a robot separated farther than this from its face has lost contact ...
MAX_GAP_S = 5.0  # s ... or separated for longer than this

# [vision]: beyond the paper (docs/robust.md); the defaults are the paper's per-frame state
FILTER = "none"  # "none" | "ekf": a filtered image state (vision.filter)
FILTER_SIGMA_PX = 1.0  # px: the detector noise the filter assumes
FILTER_PROCESS = 0.3  # the filter's process noise, as a fraction of the predicted motion per frame
HOMOGRAPHY = "dlt"  # "dlt" | "irls" | "hypotheses"
ROBUST_LOSS = "cauchy"  # "huber" | "cauchy"
INLIER_PX = 3.0  # px
HYPOTHESES = 32
STILL_FRAMES = 1  # frames averaged for each image of the scene at rest (the target image, calibration views, first image)
# [camera]: the simulated detector's faults (0: none, the paper's camera)
DROPOUT = 0.0  # probability that a feature goes undetected in a frame
OUTLIER_PROB = 0.0  # probability that a detected feature is a false match
OUTLIER_PX = 20.0  # px: a false match lies uniformly within this distance of the true feature
# [object]
FEATURE_COUNT = 8  # features of object.features = "texture": the 4 top-face corners and FEATURE_COUNT - 4 inside
# [control]: the endgame (control.endgame)
ENDGAME = "paper"  # "paper" | "hold_bearing"
ENDGAME_RHO = 0.1  # units of L: "hold_bearing" holds the target's bearing below this rho_bar
# [control]: the choice of the pushing points (control.pushing_points; control.selection)
PUSHING_POINTS = "offset"  # "offset" (robots.offset_fraction after (22)) | "margin" (with the direction, by a margin)
MIN_OFFSET = 0.2  # units of L: "margin": the least lateral offset (two robots of 0.15 m radius side by side on 0.8 m^2)
MIN_MARGIN = 0.2  # "margin": the margin a pair needs before V (22) ranks it
MARGIN_STANCE = "margin"  # "margin": at the chosen delta, the offset of largest margin | "wide": the widest admissible

# [[cases]]: start poses (x m, y m, theta deg), each pushed to (0, 0, 0)
CASES = (("case0", (4.0, -6.0, -50.0)), ("case1", (2.0, -11.0, 0.0)), ("case2", (-3.0, -8.0, 40.0)))
