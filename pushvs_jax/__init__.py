"""pushvs_jax: batch simulation of uncalibrated image-based pushing with two mobile robots.

The public API, one line per name, grouped by room (the README's "Architecture" shows the layout). Each
room's package keeps its full API: ``pushvs_jax.vision``, ``pushvs_jax.control``, ``pushvs_jax.loop``,
``pushvs_jax.sim``, ``pushvs_jax.study``, ``pushvs_jax.geometry``.

Importing the package changes nothing in the process: no environment variable, no XLA flag, no JAX setting.

Example (the paper's three pushes, float32, 120 s each; the controller stops them from the image, and the
true final pose is graded against the tolerance, 5 cm and 2 degrees):
    >>> import pushvs_jax as pv
    >>> s = pv.batched_rollout(pv.LoopSettings.paper())(pv.RolloutParams.paper()).summary
    >>> [pv.Outcome(int(o)).name for o in s.outcome], [round(float(t), 1) for t in s.t_stop]
    (['CONVERGED', 'CONVERGED', 'CONVERGED'], [49.3, 52.0, 50.2])
"""

from ._version import __version__ as __version__

# control: image state in, commands out
from .control import Gains as Gains
from .control import choose_direction as choose_direction
from .control import condition_margins as condition_margins
from .control import object_command as object_command

# the closed loop and its plants
from .failures import Failure as Failure
from .failures import Outcome as Outcome
from .loop import LoopSettings as LoopSettings
from .loop import RolloutOutput as RolloutOutput
from .loop import RolloutParams as RolloutParams
from .loop import Summary as Summary
from .loop import batched_rollout as batched_rollout
from .loop import rollout as rollout

# sim: the world the controller never sees
from .sim.camera import Camera as Camera
from .sim.camera import add_pixel_noise as add_pixel_noise
from .sim.camera import look_at as look_at
from .sim.camera import project as project
from .sim.plant import Plant as Plant
from .sim.plant import get_plant as get_plant
from .sim.plant import register_plant as register_plant

# study: configs, runs and their results
from .study.config import Config as Config
from .study.config import ConfigError as ConfigError
from .study.config import default_config as default_config
from .study.config import load_config as load_config
from .study.experiment import reproduce_paper as reproduce_paper
from .study.sweep import load_results as load_results
from .study.sweep import load_study as load_study
from .study.sweep import run_sweep as run_sweep

# vision: image points in, similarity-plane state out
from .vision import HomographyStatus as HomographyStatus
from .vision import ImageState as ImageState
from .vision import RectifierLevel as RectifierLevel
from .vision import RectifierMode as RectifierMode
from .vision import VisionStatus as VisionStatus
from .vision import estimate_homography as estimate_homography
from .vision import fuse_rectifiers as fuse_rectifiers
from .vision import image_state as image_state
from .vision import observe as observe
from .vision import rectify_frame as rectify_frame
