"""The figure of sweeps/robust_scale.toml: success against pixel noise, one line per object size in the image.

    python sweeps/robust_scale_figure.py RUN_DIR [--out FILE_STEM]

RUN_DIR is the output of ``pushvs run sweeps/robust_scale.toml`` (either size).  One panel per variant; the size
of the box in the image is read off the focal length (the box is about 29 px across at the target with the
paper's 1000 px, and its image scales with the focal length).  Writes FILE_STEM.png and .pdf (default:
RUN_DIR/figures/robust_scale).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from pushvs_jax import load_study
from pushvs_jax.failures import Outcome
from pushvs_jax.paper import CAMERA_FOCAL_PX as PAPER_FOCAL_PX

PAPER_BOX_PX = 29.0  # the box's size in the paper's image (focal CAMERA_FOCAL_PX) at the target


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    study = load_study(args.run_dir)
    out = args.out or args.run_dir / "figures" / "robust_scale"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(7.0, 2.4), layout="constrained")
    axes = fig.subplots(1, len(study), sharey=True, squeeze=False)[0]
    for ax, (name, res) in zip(axes, study.items(), strict=True):
        for key in ("camera.noise_px", "camera.focal_px", "outcome"):
            if key not in res:
                raise SystemExit(f"{args.run_dir}: variant {name} has no {key!r}: not a run of sweeps/robust_scale.toml")
        sigma, focal, outcome = (np.asarray(res[k]) for k in ("camera.noise_px", "camera.focal_px", "outcome"))
        for f in np.unique(focal):
            levels = np.unique(sigma[focal == f])
            rate = [np.mean(outcome[(focal == f) & np.isclose(sigma, s)] == Outcome.CONVERGED) for s in levels]
            ax.plot(levels, rate, marker="o", ms=2.5, lw=1.0, label=f"{PAPER_BOX_PX * f / PAPER_FOCAL_PX:.0f} px")
        ax.set_title(name, fontsize="medium")
        ax.set_xlabel("pixel noise σ [px]")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (user's tolerance)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", title="box in the image", fontsize="small")
    for ext in ("png", "pdf"):
        fig.savefig(out.with_suffix(f".{ext}"), dpi=200)
    print(f"wrote {out}.png, .pdf")


if __name__ == "__main__":
    main()
