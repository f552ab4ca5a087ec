"""pushvs_jax: batch simulation of uncalibrated image-based pushing with two mobile robots.

Public API, by room (see the README for the architecture):

* vision (image points in, state out): ``estimate_homography``,
  ``rectify_frame``, ``fuse_rectifiers``, ``image_state``, ``observe``, ...
* control (state in, commands out): ``choose_direction``, ...
* sim (the world the controller never sees): ``Camera``, ``look_at``,
  ``project``, ``add_pixel_noise``, ...
"""

import os as _os


def _xla_cpu_workaround() -> None:
    """Turn off XLA:CPU's YNNPACK fusions on jaxlib 0.10 (before any backend starts).

    With them, the compiled rollout deadlocks on a CPU from a batch of about
    1000 rollouts on (every thread waits; nothing runs): seen with jaxlib
    0.10.2 on 2 cores, in the bench and in sweeps alike; batches of 768 and
    below ran.  Without them the same program runs at every size.  Skipped
    when XLA_FLAGS already names the option, or PUSHVS_KEEP_XLA_FLAGS is set.
    """
    flags = _os.environ.get("XLA_FLAGS", "")
    if _os.environ.get("PUSHVS_KEEP_XLA_FLAGS") or "ynn_fusion_type" in flags:
        return
    try:
        from importlib.metadata import version

        jaxlib_version = version("jaxlib")
    except Exception:  # pragma: no cover - jaxlib not installed as a distribution
        return
    if jaxlib_version.startswith("0.10."):
        _os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_experimental_ynn_fusion_type=").strip()


_xla_cpu_workaround()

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
