"""Videos: rendered from the record after the run, decodable, of the right length
and size, changing over time, and never touching the run's numbers."""

import json
import multiprocessing
import os

import imageio.v2 as imageio
import numpy as np
import pytest
from cli_helper import cli as _cli

import swarm_mj
import swarm_mj.outputs.render as render
from swarm_mj.common import machine
from swarm_mj.outputs.render import (
    VideoOptions,
    _placed_shape,
    delivered_links,
    frame_iterations,
    frame_poses,
    frame_times,
    render_video,
)
from swarm_mj.scenario import ScenarioError

SMALL = VideoOptions(width=160, height=96, fps=10)


def _frames(path):
    reader = imageio.get_reader(path)
    try:
        return np.array([f for f in reader])
    finally:
        reader.close()


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_video_decodes_with_the_expected_frames_and_changes(tmp_path, model):
    r = swarm_mj.simulate("formation-square", model, overrides={"iterations": 25})
    path = tmp_path / "v.mp4"
    count = render_video(r.scenario, r.trajectory, path, SMALL, label=model)
    frames = _frames(path)
    # 2.5 s at 10 fps: frames at 0, 0.1, ..., 2.5 s
    assert count == len(frames) == 26
    assert frames.shape[1:] == (96, 160, 3)
    steps = np.abs(np.diff(frames.astype(int), axis=0)).mean(axis=(1, 2, 3))
    assert steps.min() > 0.0, "a frame repeats its predecessor exactly"
    assert np.abs(frames[-1].astype(int) - frames[0]).mean() > 1.0


def test_playback_speed_sets_the_frame_count(tmp_path):
    r = swarm_mj.simulate("formation-square", overrides={"iterations": 20})
    fast = VideoOptions(width=64, height=48, fps=10, speed=2.0)
    assert len(frame_times(r.trajectory, fast)) == 11  # 2 s at 2x, 10 fps
    count = render_video(r.scenario, r.trajectory, tmp_path / "v.mp4", fast)
    assert count == len(_frames(tmp_path / "v.mp4")) == 11


def test_frames_follow_the_record():
    r = swarm_mj.simulate("formation-square", "physical", overrides={"iterations": 10})
    t = r.trajectory
    times = np.array([0.0, 0.02, 0.5, 1.0])
    poses = frame_poses(t, times)
    assert np.allclose(poses[0, :, :3], t["positions"][0])
    # the physical record: the state recorded at that time, attitude included
    i = int(np.flatnonzero(np.isclose(t["state_time_s"], 0.5))[0])
    assert np.array_equal(poses[2], t["states"][i])
    assert np.allclose(poses[3, :, :3], t["positions"][-1], atol=1e-12)
    assert list(frame_iterations(t, times)) == [0, 0, 5, 9]
    ideal = swarm_mj.simulate("formation-square", overrides={"iterations": 10}).trajectory
    mid = frame_poses(ideal, np.array([0.05]))[0, :, :3]  # halfway between x(0) and x(1)
    assert np.allclose(mid, ideal["positions"][:2].mean(axis=0))


def test_orientation_free_shape_is_fitted_to_the_swarm():
    rng = np.random.default_rng(0)
    slots = rng.normal(size=(5, 3)) * [2, 2, 0]
    angle = 0.7
    rot = np.array(
        [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    )
    xyz = slots @ rot.T + [3.0, -1.0, 2.0]
    live = np.ones(5, dtype=bool)
    fitted = _placed_shape(slots, xyz, live, xyz[0], 0, fixed=False)
    assert np.allclose(fitted, xyz)
    fixed = _placed_shape(slots, xyz, live, np.array([1.0, 2.0, 3.0]), 2, fixed=True)
    assert np.allclose(fixed[2], [1.0, 2.0, 3.0]) and np.allclose(
        fixed - fixed[2], slots - slots[2]
    )


@pytest.mark.parametrize(
    "kwargs",
    [{"camera": "drone"}, {"width": 0}, {"width": 161}, {"fps": 2.5}, {"speed": 0}],
)
def test_bad_video_options_are_refused(kwargs):
    with pytest.raises(ScenarioError):
        VideoOptions(**kwargs)


def test_metrics_are_identical_with_and_without_rendering(tmp_path):
    base = ["run", "corridor", "--model", "physical", "--set", "iterations=40"]
    video = _cli(*base, "--out", "v", "--video", "--size", "96x64", "--fps", "5", cwd=tmp_path)
    plain = _cli(*base, "--out", "p", "--no-video", cwd=tmp_path)
    assert video.returncode == 0 and plain.returncode == 0, video.stderr + plain.stderr
    assert sorted(p.name for p in (tmp_path / "v").iterdir()) == [
        "metrics.json",
        "trajectory.npz",
        "video.mp4",
    ]
    assert len(_frames(tmp_path / "v" / "video.mp4")) == 21
    a, b = (json.loads((tmp_path / n / "metrics.json").read_text()) for n in ("v", "p"))
    for m in (a, b):
        m.pop("wall_time_s"), m.pop("setup_time_s")
    assert a == b
    with (
        np.load(tmp_path / "v" / "trajectory.npz") as ta,
        np.load(tmp_path / "p" / "trajectory.npz") as tb,
    ):
        assert sorted(ta.files) == sorted(tb.files)
        for key in ta.files:
            assert np.array_equal(ta[key], tb[key]), key


def test_video_needs_an_out_folder(tmp_path):
    out = _cli("run", "formation-square", "--video", cwd=tmp_path)
    assert out.returncode == 2 and "--video" in out.stderr and "--out" in out.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_links_drawn_are_those_that_carried_messages(model):
    """Dropped links and a blackout are missing from the drawing; a lost leader
    has no links; the links drawn are within range."""
    overrides = {
        "iterations": 30,
        "faults.leader_loss_iteration": 12,
        "faults.link_drop_probability": 0.3,
        "faults.blackout": [{"start": 20, "length": 3}],
        "swarm.comm_range": 3.0,
    }
    r = swarm_mj.simulate("formation-square", model, overrides=overrides)
    t = r.trajectory
    drawn = delivered_links(t, 3.0)
    in_range = delivered_links({k: v for k, v in t.items() if k != "delivered_links"}, 3.0)
    assert [len(p) for p in drawn] == t["links_up"].tolist()
    assert [len(p) for p in in_range] == t["links"].tolist()  # a record without them
    assert any(len(d) < len(a) for d, a in zip(drawn, in_range, strict=True))  # drops seen
    assert all(len(drawn[k]) == 0 for k in range(20, 23))  # the blackout
    for d, a in zip(drawn, in_range, strict=True):
        assert {tuple(p) for p in d.tolist()} <= {tuple(p) for p in a.tolist()}
    lost = int(np.flatnonzero(~t["active"][-1])[0])
    assert all(lost not in pair for k in range(13, 30) for pair in drawn[k].tolist())


def test_video_flags_without_video_are_refused(tmp_path):
    out = _cli("run", "formation-square", "--out", "o", "--size", "320x240", cwd=tmp_path)
    assert out.returncode == 2 and "--size" in out.stderr and "--video" in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_saved_run_renders_later_as_it_would_have_then(tmp_path):
    base = ["run", "formation-square", "--model", "physical", "--set", "iterations=15"]
    opts = ["--size", "96x64", "--fps", "5"]
    assert _cli(*base, "--out", "now", "--video", *opts, cwd=tmp_path).returncode == 0
    assert _cli(*base, "--out", "later", cwd=tmp_path).returncode == 0
    out = _cli("render", "later", *opts, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    now, later = _frames(tmp_path / "now" / "video.mp4"), _frames(tmp_path / "later" / "video.mp4")
    assert now.shape == later.shape == (8, 64, 96, 3)  # 1.5 s at 5 fps
    assert np.abs(now.astype(int) - later).mean() < 1.0  # the same frames, up to the encoder
    again = _cli("render", "later", *opts, cwd=tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr
    for args in (["render", "nowhere"], ["render", "later", "--out", "x.gif"]):
        bad = _cli(*args, cwd=tmp_path)
        assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


class _RawWriter:
    """Stands in for the ffmpeg writer: keeps the RGB frames it is given (before
    any encoding), optionally raising at the nth."""

    def __init__(self, path, fail_at=None, error=KeyboardInterrupt):
        open(path, "wb").close()  # as ffmpeg would
        self.frames, self.fail_at, self.error = [], fail_at, error

    def append_data(self, frame):
        if len(self.frames) == self.fail_at:
            raise self.error()
        self.frames.append(np.array(frame))

    def close(self):
        pass


def _raw_frames(monkeypatch, tmp_path, run, options, fail=None, **kwargs):
    """The frames render_video hands its writer; `fail`: (n, error) raised at the nth."""
    writers = []

    def get_writer(path, **_):
        writers.append(_RawWriter(path, *(fail or ())))
        return writers[-1]

    monkeypatch.setattr(imageio, "get_writer", get_writer)
    count = render_video(run.scenario, run.trajectory, tmp_path / "v.mp4", options, **kwargs)
    assert count == len(writers[0].frames)
    return np.stack(writers[0].frames)


def _shared_memory():
    """This process's render blocks in /dev/shm (the folder is the machine's: other
    test workers' renders come and go there)."""
    if not os.path.isdir("/dev/shm"):
        return set()
    mine = f"{render.SHARED_MEMORY_PREFIX}{os.getpid()}_"
    return {name for name in os.listdir("/dev/shm") if name.startswith(mine)}


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_worker_processes_draw_the_frames_one_process_draws(monkeypatch, tmp_path, model):
    r = swarm_mj.simulate("formation-square", model, overrides={"iterations": 20})
    here = _raw_frames(monkeypatch, tmp_path, r, SMALL, workers=1)
    apart = _raw_frames(monkeypatch, tmp_path, r, SMALL, workers=2)
    assert here.shape == apart.shape == (21, 96, 160, 3)
    # The same frames: identical but, now and then, for a few pixels (each
    # process's llvmpipe splits its rasterising over a different number of
    # threads), and each frame closest to its own, not to a neighbour.
    differs = (here != apart).any(axis=3)
    assert differs.mean() < 0.002, differs.mean()
    gap = np.abs(here[:, None].astype(int) - apart[None].astype(int)).mean(axis=(2, 3, 4))
    assert np.all(gap.diagonal()[:, None] <= gap)
    assert multiprocessing.active_children() == []


def test_a_parallel_render_encodes_a_whole_video(monkeypatch, tmp_path):
    r = swarm_mj.simulate("formation-square", overrides={"iterations": 12})
    before = _shared_memory()
    named, seen = render.shared_memory_name, []

    def name():  # the block is named so that _shared_memory() sees it
        seen.append(named())
        return seen[-1]

    monkeypatch.setattr(render, "shared_memory_name", name)
    count = render_video(r.scenario, r.trajectory, tmp_path / "v.mp4", SMALL, workers=3)
    assert len(seen) == 1 and seen[0].startswith(f"{render.SHARED_MEMORY_PREFIX}{os.getpid()}_")
    assert count == len(_frames(tmp_path / "v.mp4")) == 13
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]
    assert multiprocessing.active_children() == [] and _shared_memory() <= before


@pytest.mark.parametrize("error", [KeyboardInterrupt, OSError])
def test_an_interrupted_parallel_render_leaves_nothing_behind(monkeypatch, tmp_path, error):
    r = swarm_mj.simulate("formation-square", overrides={"iterations": 20})
    before = _shared_memory()
    with pytest.raises(error):
        _raw_frames(monkeypatch, tmp_path, r, SMALL, fail=(5, error), workers=2)
    assert list(tmp_path.iterdir()) == []  # no partial file, no video
    assert multiprocessing.active_children() == []  # no worker left running
    assert _shared_memory() <= before


def test_a_failing_worker_fails_the_render_and_leaves_nothing(monkeypatch, tmp_path):
    r = swarm_mj.simulate("formation-square", overrides={"iterations": 20})
    plan = render._plan

    def broken(*args):
        p = plan(*args)
        p.iters[7] = 10**6  # no such iteration: frame 7 cannot be drawn
        return p

    monkeypatch.setattr(render, "_plan", broken)
    with pytest.raises(RuntimeError, match="frame 7 failed in a worker process"):
        render_video(r.scenario, r.trajectory, tmp_path / "v.mp4", SMALL, workers=2)
    assert list(tmp_path.iterdir()) == []
    assert multiprocessing.active_children() == []


def test_without_worker_processes_the_frames_are_drawn_here(monkeypatch, tmp_path):
    r = swarm_mj.simulate("formation-square", overrides={"iterations": 10})

    class NoProcesses:
        def Pipe(self):
            return multiprocessing.Pipe()

        def Process(self, **_):
            raise OSError("no processes here")

    monkeypatch.setattr(render, "_context", NoProcesses)
    with pytest.warns(RuntimeWarning, match="no worker processes .no processes here"):
        frames = _raw_frames(monkeypatch, tmp_path, r, SMALL, workers=2)
    assert len(frames) == 11 and sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


def test_worker_count():
    cores = machine.cores()
    assert render._worker_count(None, render.PARALLEL_MIN_FRAMES - 1) == 1  # a short video
    assert render._worker_count(None, 10_000) == cores
    assert render._worker_count(4, 3) == 3 and render._worker_count(1, 500) == 1
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError):
            render._worker_count(bad, 500)


def test_the_coarser_floor_grid_draws_the_same_frames(monkeypatch, tmp_path):
    r = swarm_mj.simulate("corridor", overrides={"iterations": 20})
    options = VideoOptions(width=480, height=270, fps=5)
    coarse = _raw_frames(monkeypatch, tmp_path, r, options, workers=1)
    monkeypatch.setattr(render, "FLOOR_GRID", 0.1)  # the scene's own grid
    fine = _raw_frames(monkeypatch, tmp_path, r, options, workers=1)
    d = np.abs(coarse.astype(int) - fine)
    # The grid moves the vertices where the floor's specular light is computed:
    # here 0.0016 levels on average and no pixel off by more than 2, on the CI
    # machine's llvmpipe 0.0054 and 2e-4 of the pixels off by more than 3.
    assert d.mean() < 0.05 and (d.max(axis=3) > 3).mean() < 2e-3


def test_the_caption_is_stamped_in_place_as_on_a_copy():
    from PIL import Image, ImageDraw

    caption = render._Caption(720)
    frame = np.random.default_rng(1).integers(0, 256, (720, 1280, 3), dtype=np.uint8)
    text = "corridor physical    iteration 123    t = 12.34 s (2x)    leader UAV 3"
    expected = frame.copy()
    expected[: caption.band] = (expected[: caption.band] * 0.35).astype(np.uint8)
    image = Image.fromarray(expected)
    ImageDraw.Draw(image).text(
        (caption.size // 2, (caption.band - caption.size) // 2),
        text,
        font=caption.font,
        fill="white",
    )
    stamped = caption.stamp(frame, text)
    assert stamped is frame and np.array_equal(stamped, np.asarray(image))
