"""pushvs_jax: batch simulation of uncalibrated image-based pushing with two mobile robots.

Public API, by room (see the README for the architecture):

* vision (image points in, state out): ``estimate_homography``,
  ``rectify_frame``, ``fuse_rectifiers``, ``image_state``, ``observe``, ...
* control (state in, commands out): ``choose_direction``, ...
* sim (the world the controller never sees): ``Camera``, ``look_at``,
  ``project``, ``add_pixel_noise``, ...
"""

from .vision import *  # noqa: E402,F401,F403
from .vision import __all__ as _vision_all  # noqa: E402
from .control import *  # noqa: E402,F401,F403
from .control import __all__ as _control_all  # noqa: E402
from .sim.camera import Camera, add_pixel_noise, camera_center, focal_from_fov, look_at, plane_homography, project

__version__ = "0.1.0"


def load_results(out_dir):
    """Reload the results of ``pushvs run`` (see ``pushvs_jax.study.sweep.load_results``)."""
    from .study.sweep import load_results as _load

    return _load(out_dir)


def load_study(out_dir):
    """Reload a ``pushvs run`` of a config with ``[sweep.variants]``: {variant name: results}
    ({None: results} for a run without variants; see ``pushvs_jax.study.sweep.load_study``)."""
    from .study.sweep import load_study as _load

    return _load(out_dir)


__all__ = list(_vision_all) + list(_control_all) + [
    "Camera",
    "add_pixel_noise",
    "camera_center",
    "focal_from_fov",
    "look_at",
    "plane_homography",
    "project",
    "load_results",
    "load_study",
    "__version__",
]
