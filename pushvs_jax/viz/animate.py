"""Videos of a ``pushvs reproduce-paper`` run (``pushvs animate``): per case, the camera's image beside the floor.

One frame per recorded sample kept: every ``every``-th of the case's samples while it ran (from the first;
its last one always closes the video, see :func:`frame_indices`).  Left, the image (u, v px, v downwards):
the object's features now and in the target image, both robots' markers, and the controller's state ρ̄, ᾱ,
φ̄ (``est_state``) with the time.  Right, the floor (x, y m): the true object at its pose, the paths so far
of the object and both robots, the robots (a circle, filled while in contact, and its heading) and the
target.  The title names the case; on the last frame also its outcome, as the run's table says it.

Speed: by default a video runs at :data:`SPEEDUP` (10) times real time, ``fps = SPEEDUP / (every · dt)``
with dt the recording interval (1 / ``run.record_hz``), at most :data:`MAX_FPS`; the default ``every`` is
the smallest that keeps that at :data:`AUTO_FPS` (25) frames per second or fewer (``every`` = 2 at the
paper's 5 Hz).  GIF through Pillow (one palette, from the first frame, for the whole video); MP4 through
``imageio-ffmpeg`` (which brings its own ffmpeg), where it is installed.

The figure is built once per case and only its artists' data change from frame to frame; the object is
drawn from its body-frame polygon (object.polygon, or the box's corners: :func:`meta_vertices`).
"""

from __future__ import annotations

import math
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon
from PIL import Image
from tqdm import tqdm

from ..study.experiment import load_paper_run, outcome_text
from ..study.io import write_atomic
from .paper import recorded_pixels, run_meta
from .style import COLOURS, TARGET_LINE, object_vertices, polygon_outline, style, target_patch

__all__ = [
    "AUTO_FPS",
    "FORMATS",
    "MAX_FPS",
    "SPEEDUP",
    "AnimationError",
    "animate_run",
    "convex_hull",
    "frame_indices",
    "image_window",
    "meta_vertices",
    "require_encoder",
    "video_rate",
]

SPEEDUP = 10.0  # the default video runs this many times faster than the simulated push
AUTO_FPS = 25.0  # the default --every keeps the default frame rate at or below this
MAX_FPS = 50.0  # a GIF's delays are in hundredths of a second, and viewers slow down shorter ones
FORMATS = ("gif", "mp4")
DPI = 100
PANEL_IN = 3.4  # height of the two panels (in)
MP4_HINT = "pip install imageio-ffmpeg"
ZOOM_MARGIN = 0.25  # the zoomed camera panel: what it draws, plus this fraction of its size on each side

_OBJECT, _ROBOTS = COLOURS[0], (COLOURS[1], COLOURS[2])


class AnimationError(ValueError):
    """A video that cannot be made as asked (an unknown case, an encoder not installed); the message is one line."""


# --------------------------------------------------------------------------- what is drawn


def frame_indices(valid: np.ndarray | None, T: int, every: int) -> np.ndarray:
    """The samples a video draws: 0, every, 2·every, ... while the case ran, and its last sample.

    Args:
        valid: (T,) bool, the samples while the rollout still ran (None: all T).
        T: the number of recorded samples.
        every: keep every ``every``-th sample (>= 1).

    Returns:
        The sample indices, increasing; ``ceil((n - 1) / every) + 1`` of them for n samples while it ran
        (empty when none was).
    """
    ran = np.ones(T, bool) if valid is None else np.asarray(valid, bool)[:T]
    n = int(np.flatnonzero(ran)[-1]) + 1 if ran.any() else 0
    idx = np.arange(0, n, every)
    return idx if n == 0 or idx[-1] == n - 1 else np.append(idx, n - 1)


def video_rate(t: np.ndarray, every: int | None, fps: float | None) -> tuple[int, float]:
    """(every, fps) with the defaults filled in: :data:`SPEEDUP` times real time, every as small as keeps the
    rate at :data:`AUTO_FPS` or below, fps at most :data:`MAX_FPS` (module docstring)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    dt = dt if math.isfinite(dt) and dt > 0 else 1.0
    if every is None:
        every = max(1, math.ceil(SPEEDUP / (AUTO_FPS * dt) - 1e-9))
    return every, fps if fps is not None else min(SPEEDUP / (every * dt), MAX_FPS)


def meta_vertices(meta: Mapping) -> np.ndarray:
    """The object's body-frame polygon (N, 2) m, counter-clockwise: ``meta["polygon"]``, else the box's corners
    (``meta["box_size"]``)."""
    return object_vertices(meta["box_size"], meta.get("polygon"))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """The convex hull (M, 2) of ``points`` (N, 2), counter-clockwise (Andrew's monotone chain); the finite
    points only.  The image of the object's top face is convex, so its features' hull is its outline
    whichever features the run tracked (corners, outline points, texture inside)."""
    p = np.asarray(points, dtype=float)
    p = np.unique(p[np.isfinite(p).all(axis=1)], axis=0)  # sorted by u, then v
    if len(p) < 3:
        return p

    def turns_left(o, a, b) -> bool:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]) > 0

    def half(pts) -> list:
        out: list = []
        for q in pts:
            while len(out) >= 2 and not turns_left(out[-2], out[-1], q):
                out.pop()
            out.append(q)
        return out[:-1]

    return np.array(half(p) + half(p[::-1]))


def _case_index(meta: Mapping, run_dir, case: str | None) -> list[int]:
    names = list(meta["case_names"])
    if case is None:
        return list(range(len(names)))
    if case not in names:
        raise AnimationError(f"{run_dir}: no case {case!r}; the cases: {', '.join(names)}")
    return [names.index(case)]


# --------------------------------------------------------------------------- the frame


def _floor_extent(traj: Mapping, c: int, idx: np.ndarray, vertices: np.ndarray, radius: float):
    """(lower, upper) corners of what the floor panel ever shows of case c, padded."""
    pose = np.asarray(traj["object_pose"], dtype=float)[c, idx]
    pts = [polygon_outline((0.0, 0.0, 0.0), vertices), pose[:, :2]]
    pts += [polygon_outline(p, vertices) for p in pose[[0, -1]]]
    if "robot_pose" in traj:
        rob = np.asarray(traj["robot_pose"], dtype=float)[c, idx, :, :2].reshape(-1, 2)
        pts += [rob - radius, rob + radius]
    allp = np.concatenate(pts)
    allp = allp[np.isfinite(allp).all(axis=1)]
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.06 * float(np.max(hi - lo)) + radius
    return lo - pad, hi + pad


def image_window(traj: Mapping, c: int, idx: np.ndarray, W: float, H: float, margin: float = ZOOM_MARGIN):
    """The part of the W x H image the camera panel shows: (u0, u1, v0, v1) px.

    Everything the video draws there (the features, the markers and the target over the samples ``idx``), grown
    by ``margin`` of its size on each side and widened to the image's aspect ratio, so that the panel keeps its
    shape; the whole image where that is larger or nothing is recorded."""
    p = recorded_pixels(traj, c, idx)
    if not len(p):
        return 0.0, W, 0.0, H
    lo, hi = p.min(0), p.max(0)
    centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2 * (1 + 2 * margin), 10.0)
    half = np.maximum(half, half[::-1] * np.array([W / H, H / W]))  # the image's aspect ratio
    if half[0] >= W / 2 or half[1] >= H / 2:
        return 0.0, W, 0.0, H
    centre = np.clip(centre, half, np.array([W, H]) - half)  # inside the image
    return centre[0] - half[0], centre[0] + half[0], centre[1] - half[1], centre[1] + half[1]


def _num(v: float, fmt: str) -> str:
    """v in ``fmt`` with a true minus sign, no "-0.0", and a dash for NaN (a frame without a state)."""
    if not math.isfinite(v):
        return "\u2014"
    s = format(v, fmt)
    return format(0.0, fmt) if float(s) == 0 else s.replace("-", "\u2212")


class _CaseFrames:
    """The figure of one case's video; :meth:`draw` renders the frame of sample i as an (H, W, 3) uint8 array."""

    def __init__(self, traj: Mapping, meta: Mapping, c: int, idx: np.ndarray, outcome: str, full_image: bool = False) -> None:
        self.traj, self.c, self.last = traj, c, int(idx[-1])
        self.name = str(meta["case_names"][c])
        self.outcome = outcome
        self.vertices = meta_vertices(meta)
        self.radius = float(meta["robot_radius"])
        self.pose = np.asarray(traj["object_pose"], dtype=float)[c]
        self.rob = np.asarray(traj["robot_pose"], dtype=float)[c] if "robot_pose" in traj else None
        W, H = (float(v) for v in meta["image_size"])
        lo, hi = _floor_extent(traj, c, idx, self.vertices, self.radius)
        floor_w = PANEL_IN * float(np.clip((hi[0] - lo[0]) / (hi[1] - lo[1]), 0.5, 2.0))
        size_px = np.round(np.array([PANEL_IN * W / H + floor_w + 0.9, PANEL_IN + 0.9]) * DPI / 2) * 2  # even: MP4
        self.fig = Figure(figsize=tuple(size_px / DPI), dpi=DPI, layout="constrained")
        self.canvas = FigureCanvasAgg(self.fig)
        cam, floor = self.fig.subplots(1, 2, width_ratios=[PANEL_IN * W / H, floor_w])
        window = (0.0, W, 0.0, H) if full_image else image_window(traj, c, idx, W, H)
        self._image_panel(cam, window, (W, H))
        self._floor_panel(floor, lo, hi)
        self.title = self.fig.suptitle(self.name)
        self._legend()
        self.canvas.draw()
        self.fig.set_layout_engine("none")  # laid out once: the frames differ only in their data

    def _image_panel(self, ax, window: tuple[float, float, float, float], size: tuple[float, float]) -> None:
        u0, u1, v0, v1 = window
        ax.set_xlim(u0, u1)
        ax.set_ylim(v1, v0)  # image rows grow downwards
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("$u$ (px)")
        ax.set_ylabel("$v$ (px)")
        whole = (u0, u1, v0, v1) == (0.0, size[0], 0.0, size[1])
        ax.set_title("camera image" if whole else f"camera image (part of its {size[0]:.0f} x {size[1]:.0f} px)", fontsize=8)
        if "target_px" in self.traj:
            ax.add_patch(target_patch(convex_hull(np.asarray(self.traj["target_px"], dtype=float)), edgecolor="0.1"))
        self.feat_poly = ax.add_patch(
            Polygon(np.zeros((3, 2)), closed=True, facecolor=mpl.colors.to_rgba(_OBJECT, 0.18), edgecolor=_OBJECT, zorder=3)
        )
        (self.feat_pts,) = ax.plot([], [], linestyle="none", marker="o", markersize=2.5, color=_OBJECT, zorder=4)
        (self.centroid,) = ax.plot([], [], color=_OBJECT, linewidth=0.8, alpha=0.7, zorder=3)
        self.markers = [ax.plot([], [], "-o", color=col, markersize=2.5, linewidth=1.2, zorder=5)[0] for col in _ROBOTS]
        self.state_text = ax.text(
            0.03,
            0.97,
            "",
            transform=ax.transAxes,
            ha="left",
            va="top",
            fontsize=7,
            zorder=6,
            bbox={"boxstyle": "round,pad=0.3", "facecolor": "white", "edgecolor": "0.7", "alpha": 0.9},
        )

    def _floor_panel(self, ax, lo: np.ndarray, hi: np.ndarray) -> None:
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("$x$ (m)")
        ax.set_ylabel("$y$ (m)")
        ax.set_title("top view (ground truth)", fontsize=8)
        ax.add_patch(target_patch(polygon_outline((0.0, 0.0, 0.0), self.vertices)[:-1]))
        ax.plot([0.0], [0.0], marker="+", color="0.15", markersize=6, markeredgewidth=0.9, zorder=3)
        (self.path,) = ax.plot([], [], color=_OBJECT, linewidth=1.6, zorder=4)
        self.box = ax.add_patch(
            Polygon(self.vertices, closed=True, facecolor=mpl.colors.to_rgba(_OBJECT, 0.25), edgecolor=_OBJECT, zorder=4)
        )
        self.robots: list[tuple[Line2D, Circle, Line2D]] = []
        for col in _ROBOTS if self.rob is not None else ():
            (trace,) = ax.plot([], [], color=col, linewidth=0.7, zorder=3)
            disc = ax.add_patch(Circle((0.0, 0.0), self.radius, edgecolor=col, linewidth=0.9, zorder=5))
            (heading,) = ax.plot([], [], color=col, linewidth=1.2, zorder=6)
            self.robots.append((trace, disc, heading))

    def _legend(self) -> None:
        handles: list[Any] = [
            Patch(facecolor=mpl.colors.to_rgba(_OBJECT, 0.25), edgecolor=_OBJECT, label="object (features, box)"),
            Line2D([], [], color=_ROBOTS[0], marker="o", markersize=3, label="left robot"),
            Line2D([], [], color=_ROBOTS[1], marker="o", markersize=3, label="right robot"),
            Patch(facecolor="none", edgecolor="0.15", label="target", **TARGET_LINE),
        ]
        self.fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=7)

    def draw(self, i: int) -> np.ndarray:
        """The frame of sample ``i``: (H, W, 3) uint8."""
        c, traj = self.c, self.traj
        if "features_px" in traj:
            f = np.asarray(traj["features_px"][c, : i + 1], dtype=float)
            hull = convex_hull(f[-1])
            self.feat_poly.set_visible(len(hull) >= 3)
            self.feat_poly.set_xy(hull if len(hull) >= 3 else np.zeros((3, 2)))
            self.feat_pts.set_data(f[-1, :, 0], f[-1, :, 1])
            cen = f.mean(axis=1)
            self.centroid.set_data(cen[:, 0], cen[:, 1])
        if "marker_px" in traj:
            for line, mk in zip(self.markers, np.asarray(traj["marker_px"][c, i], dtype=float), strict=True):
                line.set_data(mk[:, 0], mk[:, 1])  # rear, front
        self.state_text.set_text(self._state_text(i))
        self.path.set_data(self.pose[: i + 1, 0], self.pose[: i + 1, 1])
        self.box.set_xy(polygon_outline(self.pose[i], self.vertices))
        self._draw_robots(i)
        if i == self.last:
            self.title.set_text(f"{self.name}: {self.outcome}" if self.outcome else self.name)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def _state_text(self, i: int) -> str:
        t = float(np.asarray(self.traj["t"], dtype=float).reshape(-1)[i])
        lines = [f"$t$ = {t:.2f} s"]
        if "est_state" in self.traj:
            rho, alpha, phi = (float(v) for v in np.asarray(self.traj["est_state"][self.c, i], dtype=float))
            lines += [
                rf"$\bar{{\rho}}$ = {_num(rho, '.3f')} $L$",
                rf"$\bar{{\alpha}}$ = {_num(math.degrees(alpha), '.1f')}$\degree$",
                rf"$\bar{{\phi}}$ = {_num(math.degrees(phi), '.1f')}$\degree$",
            ]
        return "\n".join(lines)

    def _draw_robots(self, i: int) -> None:
        if self.rob is None:
            return
        contact = np.asarray(self.traj["contact"][self.c, i], bool) if "contact" in self.traj else np.ones(2, bool)
        for r, ((trace, disc, heading), col) in enumerate(zip(self.robots, _ROBOTS, strict=True)):
            x, y, h = self.rob[i, r]
            trace.set_data(self.rob[: i + 1, r, 0], self.rob[: i + 1, r, 1])
            disc.set_center((x, y))
            disc.set_facecolor(mpl.colors.to_rgba(col, 0.55 if contact[r] else 0.08))
            # heading measured from +y, counter-clockwise (geometry.direction)
            heading.set_data([x, x - self.radius * math.sin(h)], [y, y + self.radius * math.cos(h)])


# --------------------------------------------------------------------------- files


class _GifFrames:
    """The frames of a GIF, on one palette (the first frame's), written at :meth:`finish`."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.duration_ms = path, 1000.0 / fps
        self.frames: list[Image.Image] = []

    def add(self, rgb: np.ndarray) -> None:
        img = Image.fromarray(rgb)
        first = self.frames[0] if self.frames else img.quantize(colors=255, dither=Image.Dither.NONE)
        self.frames.append(img.quantize(palette=first, dither=Image.Dither.NONE) if self.frames else first)

    def finish(self) -> None:
        first, rest = self.frames[0], self.frames[1:]
        save = lambda tmp: first.save(tmp, format="GIF", save_all=True, append_images=rest, duration=self.duration_ms, loop=0)
        write_atomic(self.path, save)

    def abort(self) -> None:
        self.frames.clear()


class _Mp4Frames:
    """An MP4 (H.264) streamed to ``path`` + ".tmp" through imageio-ffmpeg's ffmpeg, renamed at :meth:`finish`."""

    def __init__(self, path: Path, fps: float) -> None:
        import imageio_ffmpeg  # checked by require_encoder

        self.path, self.fps = path, fps
        self.tmp = path.with_name(path.name + ".tmp")
        self.writer: Any = None  # the generator of imageio_ffmpeg.write_frames, opened at the first frame
        self.open = lambda size: imageio_ffmpeg.write_frames(
            str(self.tmp), size, fps=fps, codec="libx264", macro_block_size=2, output_params=["-f", "mp4"]
        )

    def add(self, rgb: np.ndarray) -> None:
        if self.writer is None:
            self.writer = self.open((rgb.shape[1], rgb.shape[0]))
            with warnings.catch_warnings():  # JAX warns of every fork; this one only execs ffmpeg
                warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
                self.writer.send(None)
        self.writer.send(np.ascontiguousarray(rgb).tobytes())

    def finish(self) -> None:
        if self.writer is not None:
            self.writer.close()
        write_atomic(self.path, lambda tmp: None)  # the frames are in tmp already: flush it, rename it into place

    def abort(self) -> None:
        if self.writer is not None:
            self.writer.close()
        self.tmp.unlink(missing_ok=True)


def require_encoder(fmt: str) -> None:
    """Raise AnimationError (before any work) when ``fmt`` cannot be written here."""
    if fmt not in FORMATS:
        raise AnimationError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if fmt == "mp4":
        try:
            import imageio_ffmpeg

            imageio_ffmpeg.get_ffmpeg_exe()
        except (ImportError, RuntimeError) as e:
            raise AnimationError(f"--format mp4 needs an ffmpeg encoder: {MP4_HINT} ({e}); or use --format gif") from None


def _write_video(frames: _CaseFrames, idx: np.ndarray, path: Path, fmt: str, fps: float, progress: bool) -> None:
    sink = _GifFrames(path, fps) if fmt == "gif" else _Mp4Frames(path, fps)
    try:
        with tqdm(
            total=len(idx), unit=" frames", desc=path.name, file=sys.stderr, disable=not progress, dynamic_ncols=True
        ) as bar:
            for i in idx:
                sink.add(frames.draw(int(i)))
                bar.update(1)
        sink.finish()
    except BaseException:
        sink.abort()
        raise


def animate_run(
    run_dir: str | Path,
    *,
    case: str | None = None,
    out: str | Path | None = None,
    fmt: str = "gif",
    fps: float | None = None,
    every: int | None = None,
    full_image: bool = False,
    progress: bool = True,
    log=print,
) -> list[Path]:
    """Write a video of each case (or of ``case``) of a saved ``pushvs reproduce-paper`` run.

    Args:
        run_dir: the run's output directory (``summary.json``, ``trajectories.npz``).
        case: the case's name (default: every case, one file each).
        out: the file (only when one video is made; default ``run_dir/video_<case>.<fmt>``).
        fmt: ``"gif"`` (Pillow) or ``"mp4"`` (needs imageio-ffmpeg).
        fps, every: frames per second and the samples kept (defaults: :func:`video_rate`).
        full_image: the camera panel shows the whole image (default: the part where the object, the robots' markers
            and the target are, :func:`image_window`).
        progress: a progress bar per video on stderr.
        log: where the written files are reported.

    Returns:
        The written paths.

    Raises:
        RunDirError: a file of the run missing or unreadable.
        AnimationError: an unknown case, ``out`` with several cases, or no encoder for ``fmt``.
    """
    traj, doc = load_paper_run(run_dir)
    meta = run_meta(doc, traj)
    cases = _case_index(meta, run_dir, case)
    if out is not None and len(cases) > 1:
        raise AnimationError(f"--out names one video; choose one with --case (the cases: {', '.join(meta['case_names'])})")
    require_encoder(fmt)
    every, fps = video_rate(traj["t"], every, fps)
    rows = doc.get("cases") or []
    written = []
    with style():
        for c in cases:
            name = meta["case_names"][c]
            T = np.asarray(traj["t"]).reshape(-1).shape[0]
            idx = frame_indices(traj["valid"][c] if "valid" in traj else None, T, every)
            if not len(idx):
                raise AnimationError(f"{run_dir}: case {name!r} has no valid sample to draw")
            path = Path(out) if out is not None else Path(run_dir) / f"video_{name}.{fmt}"
            path.parent.mkdir(parents=True, exist_ok=True)
            outcome = outcome_text(rows[c]) if c < len(rows) else ""
            _write_video(_CaseFrames(traj, meta, c, idx, outcome, full_image), idx, path, fmt, fps, progress)
            log(f"wrote {path} ({len(idx)} frames at {fps:.3g} fps, {path.stat().st_size / 1e3:.0f} kB)")
            written.append(path)
    return written
