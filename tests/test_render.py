"""Videos of recorded episodes: GIF (Pillow) and MP4 (the real ffmpeg of imageio-ffmpeg), their
sizes, frame counts and pace, the up-front path check, and that a failed write leaves nothing
behind. Frames are made by hand here (no simulator); tests/test_drive.py records real episodes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from irpred.planning.render import VIDEO_SUFFIXES, EpisodeRecorder, _Frame, check_video_path


def recorder(n: int) -> EpisodeRecorder:
    """An ego driving along x past one parked car, ``n`` frames of 0.1 s."""
    rec = EpisodeRecorder(view_m=20.0)
    for i in range(n):
        vehicles = np.array([[0.8 * i, 0.0, 0.0, 4.5, 1.8], [12.0, 3.5, 0.0, 4.5, 1.8]])
        rec.frames.append(_Frame(time=0.1 * i, vehicles=vehicles, crashed=np.array([False, i == n - 1]),
                                 speed=8.0, text=f"frame {i}"))
    return rec


def mp4_frames(path: Path) -> tuple[dict, list[np.ndarray]]:
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return meta, [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader]


def test_an_episode_is_written_as_a_gif_with_one_frame_per_step(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "e.gif"
    recorder(7).write_video(out, title="t", fps=10)
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 7 and im.info["duration"] == 100
        assert im.size == (448, 476)  # 6.4 x 6.8 in at 70 dpi


def test_an_episode_is_written_as_an_h264_mp4_with_one_frame_per_step(tmp_path: Path) -> None:
    out = tmp_path / "e.mp4"
    recorder(12).write_video(out, title="t", fps=10)
    meta, frames = mp4_frames(out)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p") and meta["fps"] == 10.0
    assert len(frames) == 12
    # 640 x 680 at 100 dpi, padded (not rescaled) to whole 16-pixel macro blocks
    assert meta["size"] == (640, 688)
    assert frames[0][-8:].min() > 240  # the padding rows are white
    # the frames move: the view follows the ego (8.8 m in 11 steps), so the parked car (tab:blue)
    # is drawn further left in the last frame than in the first
    blue = [np.argwhere((f[..., 0] < 90) & (f[..., 1] > 90) & (f[..., 1] < 150) & (f[..., 2] > 150))
            for f in (frames[0], frames[-2])]
    assert len(blue[0]) > 500 and len(blue[1]) > 500
    assert blue[0][:, 1].mean() - blue[1][:, 1].mean() > 60


@pytest.mark.parametrize("name", ["e.avi", "e", "e.gif.txt"])
def test_a_video_path_with_another_suffix_is_refused_naming_the_rule(tmp_path: Path, name: str) -> None:
    with pytest.raises(ValueError, match=r"--video: .* must end in one of \.gif, \.mp4"):
        check_video_path(tmp_path / name, "--video")
    with pytest.raises(ValueError, match="write_video"):
        recorder(2).write_video(tmp_path / name)
    assert list(tmp_path.iterdir()) == []
    assert VIDEO_SUFFIXES == (".gif", ".mp4")
    check_video_path(tmp_path / "E.MP4")  # the case of the suffix does not matter


def test_mp4_without_imageio_ffmpeg_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if it were not installed: import fails
    with pytest.raises(ValueError, match=r"imageio-ffmpeg.*irpred\[video\]"):
        check_video_path(tmp_path / "e.mp4", "--video")
    with pytest.raises(ValueError, match=r"write_mp4: .*irpred\[video\]"):
        recorder(2).write_mp4(tmp_path / "e.mp4")
    check_video_path(tmp_path / "e.gif")  # GIFs need nothing more
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", VIDEO_SUFFIXES)
def test_a_failed_write_keeps_the_old_video_and_leaves_no_partial_file(tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"e{suffix}"
    out.write_bytes(b"the previous video")
    rec = recorder(6)
    rec.frames[4].vehicles = np.zeros((2, 3))  # a broken snapshot: drawing it fails mid-way
    with pytest.raises(ValueError):
        rec.write_video(out)
    assert out.read_bytes() == b"the previous video"
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


def test_a_written_video_has_the_usual_permissions(tmp_path: Path) -> None:
    import os

    old = os.umask(0o022)
    try:
        recorder(2).write_video(tmp_path / "e.gif")
    finally:
        os.umask(old)
    assert (tmp_path / "e.gif").stat().st_mode & 0o777 == 0o644


def test_an_empty_recording_or_a_bad_pace_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no frames recorded"):
        EpisodeRecorder().write_video(tmp_path / "e.mp4")
    with pytest.raises(ValueError, match=r"fps must be a number in \(0, 1000\], got 0"):
        recorder(2).write_video(tmp_path / "e.gif", fps=0)
    # Regression (session 32): NaN was a conversion error, 5000 a GIF of 0 ms frames, a .png given to
    # write_gif got GIF bytes, a .gif given to write_mp4 died in ffmpeg
    for fps in (float("nan"), 5000):
        with pytest.raises(ValueError, match="fps must be a number in"):
            recorder(2).write_video(tmp_path / "e.gif", fps=fps)
    with pytest.raises(ValueError, match=r"write_gif: .*x.png must end in .gif"):
        recorder(2).write_gif(tmp_path / "x.png")
    with pytest.raises(ValueError, match=r"write_mp4: .*y.gif must end in .mp4"):
        recorder(2).write_mp4(tmp_path / "y.gif")
    assert list(tmp_path.iterdir()) == []
    recorder(2).write_summary(str(tmp_path / "s.png"))  # a str, as write_video takes one
    assert [p.name for p in tmp_path.iterdir()] == ["s.png"]


def test_each_agent_is_drawn_with_its_own_most_probable_modes_session_39() -> None:
    # Regression (session 39): the modes drawn for every agent were the first agent's three most probable
    # ones; with Planner(restart_hedge=...) the probabilities differ per agent, and the steady car was
    # drawn with its probability-0 restart mode as its most probable one (the one with the ellipses)
    from types import SimpleNamespace

    from test_planning import STRAIGHT, _restarting_scene

    from irpred.planning import Planner
    from irpred.prediction import ScenePrediction

    class ThreeModes:
        """The constant-velocity future three times, as joint modes of probability 1/3."""
        dt = 0.1

        def predict(self, scenes: list) -> list[ScenePrediction]:
            from irpred.planning import ConstantVelocityPredictor

            cv = ConstantVelocityPredictor().predict(scenes)[0]
            return [ScenePrediction(means=np.repeat(cv.means, 3, 1), covariances=np.repeat(cv.covariances, 3, 1),
                                    yaw=np.repeat(cv.yaw, 3, 1), mode_probs=np.full(3, 1 / 3), lateral_probs=None,
                                    longitudinal_probs=None, valid=cv.valid, origin=cv.origin)]

    scene = _restarting_scene()
    plan = Planner(ThreeModes(), num_threads=1, restart_hedge=0.5, prune_agents=False).plan(scene, STRAIGHT)
    probs = plan.forecast.mode_probs
    assert not np.array_equal(probs[0], probs[1])  # the hedge gave the agents different probabilities
    car = SimpleNamespace(position=np.zeros(2), heading=0.0, LENGTH=5.0, WIDTH=2.0, crashed=False, speed=8.0)
    env = SimpleNamespace(vehicle=car, road=SimpleNamespace(vehicles=[car]), config={"policy_frequency": 10}, steps=1)
    rec = EpisodeRecorder()
    rec._lanes, rec._edges = [], []  # no road network to read
    rec.on_step(env, SimpleNamespace(last_plan=plan))
    modes = rec.frames[0].modes
    assert len(modes) == 3 * len(plan.forecast)
    for j in range(len(plan.forecast)):
        drawn = modes[3 * j: 3 * j + 3]
        top = [p for _, _, p, is_top in drawn if is_top]
        assert top == [probs[j].max()], (j, drawn)
        assert sorted(p for _, _, p, _ in drawn) == sorted(np.sort(probs[j])[-3:]), j
