"""pushvs animate: a video of each push of a saved reproduce-paper run, from synthetic files (no simulation)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image, ImageSequence
from pushvs_jax.cli import build_parser, main
from pushvs_jax.failures import FAILURE_NAMES, Outcome
from pushvs_jax.loop.settings import Trajectory
from pushvs_jax.study.config import config_to_dict, load_config
from pushvs_jax.study.experiment import trajectory_arrays
from pushvs_jax.viz.animate import convex_hull, frame_indices, image_window, video_rate

T, DT = 23, 0.2  # samples at the paper's 5 Hz
STOP = 12  # case1 stops running after sample 11


def _frames(C: int = 2) -> dict:
    """run_cases's recorded frames of C straight pushes along +y from (0, -3) to the target, seen from above."""
    s = np.linspace(0.0, 1.0, T)
    pose = np.zeros((C, T, 3))
    pose[..., 1] = -3.0 * (1.0 - s)
    pose[..., 2] = np.radians(10.0) * (1.0 - s)
    corners = np.array([[-0.5, -0.4], [0.5, -0.4], [0.5, 0.4], [-0.5, 0.4]])
    world = pose[..., None, :2] + corners  # the rotation does not matter to the video
    px = lambda xy: np.stack([640.0 + 150.0 * xy[..., 0], 480.0 - 150.0 * xy[..., 1]], axis=-1)
    robots = np.stack([pose + np.array([-0.3, -0.55, 0.0]), pose + np.array([0.3, -0.55, 0.0])], axis=2)  # (C, T, 2, 3)
    markers = np.stack([robots[..., :2] + [0.0, -0.05], robots[..., :2] + [0.0, 0.05]], axis=3)
    valid = np.ones((C, T), bool)
    valid[1, STOP:] = False
    return {
        "t": np.tile(np.arange(T) * DT, (C, 1)),
        "object_pose": pose,
        "robot_pose": robots,
        "est_state": np.stack([3.0 * (1.0 - s), np.zeros(T), np.radians(10.0) * (1.0 - s)], -1)[None].repeat(C, 0),
        "true_state": np.zeros((C, T, 3)),
        "cmd": np.zeros((C, T, 2)),
        "robot_cmd": np.zeros((C, T, 2, 2)),
        "contact": np.ones((C, T, 2), bool),
        "valid": valid,
        "features_px": px(world),
        "marker_px": px(markers),
        "object_vel": np.zeros((C, T, 2)),
        "vision_status": np.zeros((C, T), np.int32),
        "target_px": np.tile(px(corners), (C, 1, 1)),
    }


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A reproduce-paper output directory: trajectories.npz through the writer's own mapping, and summary.json."""
    d = tmp_path_factory.mktemp("paper")
    traj = _frames()
    assert set(traj) == set(Trajectory._fields)
    summary = {
        "failure": np.array([0, 6]),
        "outcome": np.array([Outcome.CONVERGED, Outcome.FAILED]),
        "t_stop": np.array([4.4, np.nan]),
        "strict_failure": np.array([0, 6]),
    }
    np.savez_compressed(d / "trajectories.npz", **trajectory_arrays(traj, summary))
    cfg = config_to_dict(load_config())
    rows = [
        {"name": "near", "outcome": "converged", "t_stop": 4.4},
        {"name": "far", "outcome": "failed", "failure": "contact_lost", "failure_time_s": 2.2, "failure_phase": "endgame"},
    ]
    (d / "summary.json").write_text(json.dumps({"cases": rows, "config": cfg, "failure_names": FAILURE_NAMES}))
    return d


def test_a_case_is_a_gif_of_every_fifth_sample_and_the_last(run_dir, capsys):
    out = run_dir / "near.gif"
    assert main(["animate", str(run_dir), "--case", "near", "--every", "5", "--no-progress", "--out", str(out)]) == 0
    with Image.open(out) as gif:
        frames = [f.convert("RGB") for f in ImageSequence.Iterator(gif)]
        w, h = gif.size
        durations = gif.info["duration"]
    assert len(frames) == math.ceil((T - 1) / 5) + 1 == 6  # samples 0, 5, 10, 15, 20 and the last, 22
    assert w % 2 == 0 and h % 2 == 0 and 600 <= w <= 1400 and 300 <= h <= 600 and w > h
    assert durations == 100  # 10 x real time: 5 samples of 0.2 s a frame, 10 fps
    assert np.asarray(frames[0]).std() > 10 and not np.array_equal(np.asarray(frames[0]), np.asarray(frames[-1]))
    assert f"wrote {out} (6 frames at 10 fps" in capsys.readouterr().out


def test_every_case_by_default_each_ending_where_it_stopped(run_dir):
    assert main(["animate", str(run_dir), "--every", "5", "--no-progress"]) == 0
    for name, n in (("near", 6), ("far", 4)):  # far ran samples 0-11: 0, 5, 10, 11
        with Image.open(run_dir / f"video_{name}.gif") as gif:
            assert gif.n_frames == n


def test_the_frame_rule_and_the_default_rate():
    assert frame_indices(None, 11, 5).tolist() == [0, 5, 10]
    assert frame_indices(None, 12, 5).tolist() == [0, 5, 10, 11]
    assert frame_indices(np.arange(10) < 3, 10, 1).tolist() == [0, 1, 2]
    assert frame_indices(np.zeros(4, bool), 4, 2).tolist() == []
    t = np.arange(50) * 0.2  # 5 Hz
    assert video_rate(t, None, None) == (2, pytest.approx(25.0))  # 10 x real time at <= 25 fps
    assert video_rate(t, 1, None) == (1, pytest.approx(50.0))
    assert video_rate(np.arange(50) * 0.05, None, None) == (8, pytest.approx(25.0))
    assert video_rate(np.arange(50) * 0.05, 1, None) == (1, 50.0)  # capped
    assert video_rate(t, 3, 7.0) == (3, 7.0)


def test_the_features_outline_is_their_hull():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [1.5, 0.5], [np.nan, 3]], float)
    assert convex_hull(square).tolist() == [[0, 0], [2, 0], [2, 2], [0, 2]]


def test_a_missing_run_names_the_file_and_the_command(tmp_path, capsys):
    assert main(["animate", str(tmp_path / "nothing"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "trajectories.npz: no such file" in err and "pushvs reproduce-paper" in err


def test_an_unknown_case_lists_the_cases(run_dir, capsys):
    assert main(["animate", str(run_dir), "--case", "middle", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "'middle'" in err and "the cases: near, far" in err


def test_one_out_file_for_several_cases_is_refused(run_dir, capsys):
    assert main(["animate", str(run_dir), "--out", str(run_dir / "x.gif"), "--no-progress"]) == 2
    assert "--case" in capsys.readouterr().err


def test_mp4_without_an_encoder_says_what_to_install(run_dir, capsys, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "imageio_ffmpeg", None)  # as if not installed
    assert main(["animate", str(run_dir), "--case", "near", "--format", "mp4", "--no-progress"]) == 2
    assert "pip install imageio-ffmpeg" in capsys.readouterr().err
    assert not (run_dir / "video_near.mp4").exists()


def test_reproduce_paper_takes_animate():
    assert build_parser().parse_args(["reproduce-paper", "--animate"]).animate
    assert not build_parser().parse_args(["reproduce-paper"]).animate


def test_mp4_where_imageio_ffmpeg_is_installed(run_dir):
    pytest.importorskip("imageio_ffmpeg")
    out = run_dir / "near.mp4"  # the format from the extension
    assert main(["animate", str(run_dir), "--case", "near", "--every", "5", "--no-progress", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000 and out.read_bytes()[4:8] == b"ftyp"
    assert not out.with_name("near.mp4.tmp").exists()


def test_the_camera_panel_shows_the_part_of_the_image_where_things_are():
    W, H = 1280.0, 960.0
    feats = np.array([[[600.0, 400.0], [640.0, 400.0], [640.0, 430.0], [600.0, 430.0]]] * 3)[None]
    traj = {"features_px": feats, "marker_px": np.full((1, 3, 2, 2, 2), 420.0), "target_px": feats[0, 0] - 50.0}
    u0, u1, v0, v1 = image_window(traj, 0, np.arange(3), W, H)
    pts = np.concatenate([feats.reshape(-1, 2), traj["target_px"], [[420.0, 420.0]]])
    assert u0 <= pts[:, 0].min() and pts[:, 0].max() <= u1 and v0 <= pts[:, 1].min() and pts[:, 1].max() <= v1
    assert (u1 - u0) / (v1 - v0) == pytest.approx(W / H) and u1 - u0 < W / 2
    assert 0.0 <= u0 and u1 <= W and 0.0 <= v0 and v1 <= H
    spread = dict(traj, target_px=np.array([[5.0, 5.0], [1270.0, 950.0], [5.0, 950.0], [1270.0, 5.0]]))
    assert image_window(spread, 0, np.arange(3), W, H) == (0.0, W, 0.0, H)  # as large as the image: all of it
