"""Offscreen videos of a finished run, rendered from its recorded states.

Rendering replays the record into a fresh copy of the swarm scene (EGL unless
the user chose another backend, see swarm_mj/__init__.py), so it can never
change the physics of a run. Each frame shows:

- the vehicles: the physical model's recorded poses (50 Hz); the ideal model's
  positions interpolated linearly between iterations, vehicles level;
- a coloured marker on each vehicle (a 9 cm Crazyflie is a few pixels across
  when the camera frames a 6 m swarm) and a fading trail behind it;
- the leader in gold, the highlight moving when the lead switches;
- the communication links of the topology in force at that iteration
  (recomputed from the recorded positions exactly as the planner does);
- the desired formation shape in light red, placed on the leader's target
  (hidden while the swarm flies single file);
- the obstacles (scene geoms), and a caption with the iteration, time and leader.

The chase camera follows the swarm's centroid and zooms to keep every vehicle in
view; the overview camera is fixed and frames the whole run. Written as H.264
MP4 through imageio-ffmpeg.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_mj.paths import vehicle_path
from swarm_mj.planning.formations import desired_distances
from swarm_mj.planning.topology import adjacency
from swarm_mj.scenario import Scenario, ScenarioError

CAMERAS = ("chase", "overview")
# Shadow map (texels a side): 2048 costs a CPU renderer tens of ms less per
# frame than MuJoCo's 4096, with the same look at 720p.
SHADOW_MAP = 2048
TRAIL_S = 3.0  # s of trail behind each vehicle
TRAIL_SEGMENTS = 30  # per vehicle (a longer trail is drawn coarser)
LEADER_RGBA = (1.0, 0.8, 0.0, 1.0)
LINK_RGBA = (0.85, 0.9, 1.0, 0.55)
SHAPE_RGBA = (1.0, 0.45, 0.45, 0.35)  # the light red of the paper's Fig. 1
# The chase camera looks along the swarm's overall direction of travel from
# behind, this far to one side and from above (degrees): it sees down a
# corridor rather than into its walls.
CHASE_SIDE, CHASE_ELEVATION = 20.0, -50.0
CHASE_SMOOTHING = 0.15  # per frame: the chase camera eases towards the swarm


@dataclass(frozen=True)
class VideoOptions:
    """How a video is rendered (defaults: 1280x720 at 30 fps, chase camera, shadows on,
    the floor's reflection off)."""

    width: int = 1280
    height: int = 720
    fps: int = 30
    camera: str = "chase"
    shadows: bool = True
    reflection: bool = False
    antialias: bool = False
    speed: float = 1.0  # simulated seconds per second of video

    def __post_init__(self):
        if self.camera not in CAMERAS:
            raise ScenarioError(f"camera: {self.camera!r} is not one of {', '.join(CAMERAS)}")
        for name in ("width", "height", "fps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ScenarioError(f"{name}: expected a positive integer, got {value!r}")
        if not (isinstance(self.speed, int | float) and 0 < self.speed <= 100):
            raise ScenarioError(f"speed: expected a number in (0, 100], got {self.speed!r}")
        if self.width % 2 or self.height % 2:
            size = f"{self.width}x{self.height}"
            raise ScenarioError(f"size: H.264 needs an even width and height, got {size}")


def video_name(options: VideoOptions) -> str:
    """video.mp4 for the chase camera, video-overview.mp4 for the overview."""
    return "video.mp4" if options.camera == "chase" else f"video-{options.camera}.mp4"


def frame_times(trajectory: dict, options: VideoOptions) -> np.ndarray:
    """Simulated times (s) of the frames of a video of `trajectory`: from 0 to
    the end, speed/fps apart."""
    end = float(np.asarray(trajectory["time_s"])[-1])
    return np.arange(frame_count(end, options)) * (options.speed / options.fps)


def frame_count(seconds: float, options: VideoOptions) -> int:
    """Frames of a video of `seconds` of simulated time (both ends included)."""
    return int(np.floor(seconds * options.fps / options.speed + 1e-9)) + 1


def frame_poses(trajectory: dict, times: np.ndarray) -> np.ndarray:
    """(F, N, 7) x y z qw qx qy qz of every vehicle at `times`.

    Physical runs: the latest recorded state at or before each time; ideal
    runs: positions interpolated linearly between iterations, vehicles level.
    """
    t_iter = np.asarray(trajectory["time_s"], float)  # (K + 1,)
    pos = np.asarray(trajectory["positions"], float)
    states = trajectory.get("states")
    if states is not None and len(states):
        level = np.tile([1.0, 0.0, 0.0, 0.0], (pos.shape[1], 1))
        poses = np.concatenate([np.concatenate([pos[0], level], axis=1)[None], states])
        t_state = np.concatenate([[0.0], np.asarray(trajectory["state_time_s"], float)])
        idx = np.clip(np.searchsorted(t_state, times + 1e-9) - 1, 0, len(t_state) - 1)
        return poses[idx]
    k = np.clip(np.searchsorted(t_iter, times, side="right") - 1, 0, len(t_iter) - 2)
    w = ((times - t_iter[k]) / (t_iter[k + 1] - t_iter[k]))[:, None, None]
    xyz = (1.0 - w) * pos[k] + w * pos[k + 1]
    quat = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (*xyz.shape[:2], 4))
    return np.concatenate([xyz, quat], axis=2)


def frame_iterations(trajectory: dict, times: np.ndarray) -> np.ndarray:
    """The planner iteration (0..K-1) in force at each time."""
    t_iter = np.asarray(trajectory["time_s"], float)
    count = len(trajectory["leader"])
    return np.clip(np.searchsorted(t_iter, times + 1e-9, side="right") - 1, 0, count - 1)


def render_video(
    scenario: Scenario,
    trajectory: dict,
    path: str | Path,
    options: VideoOptions = VideoOptions(),
    *,
    label: str = "",
    progress: bool = False,
) -> int:
    """Render `trajectory` (a `Result.trajectory` of `scenario`) to an MP4 at
    `path`; returns the number of frames. `label` goes into the caption;
    `progress`: a progress bar (on a terminal, or a worker's shared counter)."""
    import imageio.v2 as imageio
    import mujoco

    from swarm_mj.progress import WORK, Progress
    from swarm_mj.scene import PALETTE, build_swarm_scene

    times = frame_times(trajectory, options)
    bar = (
        Progress(len(times), f"render {Path(path).name}", weight=WORK["frame"])
        if progress
        else None
    )
    poses = frame_poses(trajectory, times)
    iters = frame_iterations(trajectory, times)
    positions = np.asarray(trajectory["positions"], float)
    active = np.asarray(trajectory["active"], bool)
    leaders = np.asarray(trajectory["leader"])
    targets = np.asarray(trajectory["leader_target"], float)
    single_file = np.asarray(trajectory["single_file"], bool)
    slots = np.asarray(trajectory["slots"], float)
    n = positions.shape[1]
    shape_edges = _shape_edges(slots, scenario.swarm.spacing, scenario.swarm.formation)
    # Consensus holds the slots' orientation; the paper's Newton method only the
    # distances, so its shape is drawn where it best fits the swarm.
    fixed = scenario.planner.method == "consensus"

    scene = build_swarm_scene(
        vehicle_path(scenario.swarm.vehicle), positions[0], scenario.obstacles
    )
    model = scene.model
    model.vis.global_.offwidth = max(options.width, model.vis.global_.offwidth)
    model.vis.global_.offheight = max(options.height, model.vis.global_.offheight)
    model.vis.quality.offsamples = 4 if options.antialias else 0  # MSAA halves the CPU renderer
    model.vis.quality.shadowsize = SHADOW_MAP
    data = mujoco.MjData(model)
    qpos_idx = scene.qpos_adr[:, None] + np.arange(7)
    colors = np.column_stack([PALETTE[np.arange(n) % len(PALETTE)], np.ones(n)]).astype(np.float32)
    trail_len = max(2, int(TRAIL_S * options.fps / options.speed))
    # Vehicles in the plan at each frame: active[k + 1] is the set iteration k
    # planned for (a vehicle lost at k is already out of it).
    frame_active = active[np.minimum(iters + 1, len(active) - 1)]
    camera = _Camera(options.camera, poses[:, :, :3], frame_active)
    caption = _Caption(options.height)
    name = f"{scenario.name} {label}".strip()
    pace = "" if options.speed == 1 else f" ({options.speed:g}x)"

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")  # renamed when complete
    renderer = mujoco.Renderer(model, height=options.height, width=options.width, max_geom=20000)
    # On a CPU renderer (llvmpipe, 720p, 2 cores) a frame costs 92 ms, 164 ms
    # with shadows, 282 ms with 4x multisampling too and 442 ms with MuJoCo's
    # defaults (the floor's reflection and a 4096 shadow map as well).
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = options.shadows
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = options.reflection
    writer = imageio.get_writer(
        partial,
        fps=options.fps,
        codec="libx264",
        quality=None,
        # crf 23 is x264's default quality; "veryfast" takes a third of the CPU of
        # its default preset, which matters while the renderer needs the cores.
        output_params=["-preset", "veryfast", "-crf", "23"],
        pixelformat="yuv420p",  # what browsers and slide software play
        macro_block_size=1,
        ffmpeg_log_level="error",
    )
    try:
        for f, t in enumerate(times):
            if bar is not None:
                bar.update(f)
            k = int(iters[f])
            data.qpos[qpos_idx] = poses[f]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)  # the lights (and shadows) follow from it
            cam = camera.at(f)
            renderer.update_scene(data, camera=cam)
            xyz = poses[f, :, :3]
            scn = renderer.scene
            live = frame_active[f]
            size = 0.012 * camera.distance  # markers keep their size on screen
            _add_trails(scn, poses[max(0, f - trail_len) : f + 1, :, :3], colors, live, size)
            for a, b in frame_links(positions, active, scenario.swarm.comm_range, k):
                _add(scn, mujoco.mjtGeom.mjGEOM_LINE, LINK_RGBA, a=xyz[a], b=xyz[b], width=2.0)
            if shape_edges is not None and not single_file[k]:
                shape = _placed_shape(slots, xyz, live, targets[k], int(leaders[k]), fixed)
                for a, b in shape_edges:
                    if not (live[a] and live[b]):
                        continue  # a lost vehicle's slot is out of the formation
                    _add(
                        scn,
                        mujoco.mjtGeom.mjGEOM_CAPSULE,
                        SHAPE_RGBA,
                        a=shape[a],
                        b=shape[b],
                        width=0.3 * size,
                    )
                for p in shape[live]:
                    _add(scn, mujoco.mjtGeom.mjGEOM_SPHERE, SHAPE_RGBA, pos=p, size=0.8 * size)
            for i in np.flatnonzero(live):
                rgba = (*colors[i, :3], 0.45)
                _add(scn, mujoco.mjtGeom.mjGEOM_SPHERE, rgba, pos=xyz[i], size=size)
            lead = int(leaders[k])
            _add(
                scn,
                mujoco.mjtGeom.mjGEOM_SPHERE,
                (*LEADER_RGBA[:3], 0.5),
                pos=xyz[lead],
                size=1.6 * size,
                label="leader",
            )
            frame = renderer.render()
            text = f"{name}    iteration {k}    t = {t:5.2f} s{pace}    leader UAV {lead}"
            writer.append_data(caption.stamp(frame, text))
    except BaseException:
        writer.close()
        renderer.close()
        partial.unlink(missing_ok=True)
        if bar is not None:
            bar.close()
        raise
    writer.close()
    renderer.close()
    os.replace(partial, path)
    if bar is not None:
        bar.update(len(times))
        bar.close()
    return len(times)


def frame_links(positions: np.ndarray, active: np.ndarray, comm_range: float, k: int):
    """The communication links (i, j), i < j, of the topology at iteration k:
    the disk graph of the measured x(k) over the vehicles in the plan, as the
    planner computes it (a vehicle lost at k has none)."""
    live = active[min(k + 1, len(active) - 1)]
    adj = adjacency(positions[k], comm_range, live)
    iu, ju = np.nonzero(np.triu(adj))
    return list(zip(iu.tolist(), ju.tolist(), strict=True))


def _shape_edges(slots: np.ndarray, spacing: float, formation: str):
    """Pairs of neighbouring slots (one spacing apart): the outline of the pattern."""
    if formation == "none" or len(slots) < 2:
        return None
    d = desired_distances(slots)
    iu, ju = np.nonzero(np.triu(np.isclose(d, spacing, rtol=1e-3), k=1))
    if iu.size == 0:  # explicit offsets without a common spacing: join each to its nearest
        near = np.where(np.eye(len(slots), dtype=bool), np.inf, d).argmin(axis=1)
        iu, ju = np.arange(len(slots)), near
    return list(zip(iu.tolist(), ju.tolist(), strict=True))


def _placed_shape(slots, xyz, live, target, leader: int, fixed: bool) -> np.ndarray:
    """The desired pattern (N, 3) in the world: its leader slot on the leader's
    target, or (orientation-free patterns) rotated about z and moved to best fit
    the live vehicles (least squares, Kabsch in the horizontal plane)."""
    if fixed or live.sum() < 2:
        return target + slots - slots[leader]
    p, q = slots[live] - slots[live].mean(axis=0), xyz[live] - xyz[live].mean(axis=0)
    h = p[:, :2].T @ q[:, :2]
    angle = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return xyz[live].mean(axis=0) + (slots - slots[live].mean(axis=0)) @ rot.T


def _add(scn, kind, rgba, *, pos=None, size=None, a=None, b=None, width=None, label="") -> None:
    """Append one decoration geom to the scene (silently dropped when it is full)."""
    import mujoco

    if scn.ngeom >= scn.maxgeom:
        return
    g = scn.geoms[scn.ngeom]
    scn.ngeom += 1
    rgba = np.asarray(rgba, dtype=np.float32)
    if a is None:
        mujoco.mjv_initGeom(
            g, kind, np.array([size, size, size]), np.asarray(pos, float), np.eye(3).ravel(), rgba
        )
    else:
        mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
        mujoco.mjv_connector(g, kind, width, np.asarray(a, float), np.asarray(b, float))
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    g.label = label


def _add_trails(scn, trail: np.ndarray, colors, live: np.ndarray, size: float) -> None:
    """Fading capsules along the last (T, N, 3) positions of each live vehicle."""
    import mujoco

    segments = len(trail) - 1
    step = max(1, -(-segments // TRAIL_SEGMENTS))
    for s in range(0, segments, step):
        alpha = 0.7 * (s + step) / max(segments, 1)
        for i in np.flatnonzero(live):
            a, b = trail[s, i], trail[min(s + step, segments), i]
            if np.allclose(a, b):
                continue
            _add(
                scn,
                mujoco.mjtGeom.mjGEOM_CAPSULE,
                (*colors[i, :3], alpha),
                a=a,
                b=b,
                width=0.25 * size,
            )


class _Camera:
    """A free camera: following the swarm (chase) or fixed on the whole run (overview)."""

    def __init__(self, kind: str, xyz: np.ndarray, live: np.ndarray):
        import mujoco

        self.kind = kind
        self.xyz = xyz  # (F, N, 3)
        self.live = live  # (F, N): the vehicles to keep in view (a lost one falls away)
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        travel = xyz[-1].mean(axis=0) - xyz[0].mean(axis=0)
        heading = np.degrees(np.arctan2(travel[1], travel[0])) if np.hypot(*travel[:2]) > 1 else 0
        self.cam.azimuth, self.cam.elevation = heading + CHASE_SIDE, CHASE_ELEVATION
        if kind == "overview":
            seen = xyz[live] if live.any() else xyz.reshape(-1, 3)
            lo, hi = seen.min(axis=0), seen.max(axis=0)
            # From the side of the overall travel, high up, framing every position.
            self.cam.azimuth, self.cam.elevation = heading + 90.0, -55.0
            self.lookat = (lo + hi) / 2.0
            self.distance = max(4.0, 0.8 * float(np.linalg.norm(hi - lo)) + 3.0)
        else:
            self.lookat, self.distance = self._fit(0)

    def _fit(self, f: int) -> tuple[np.ndarray, float]:
        pts = self.xyz[f][self.live[f]] if self.live[f].any() else self.xyz[f]
        centre = pts.mean(axis=0)
        spread = float(np.linalg.norm(pts - centre, axis=1).max())
        return centre, max(3.0, 2.8 * spread + 2.5)

    def at(self, f: int):
        if self.kind == "chase":
            centre, distance = self._fit(f)
            self.lookat = self.lookat + CHASE_SMOOTHING * (centre - self.lookat)
            # Zoom out at once (no vehicle leaves the view), in gently.
            if distance > self.distance:
                self.distance = distance
            else:
                self.distance += CHASE_SMOOTHING * (distance - self.distance)
        self.cam.lookat[:] = self.lookat
        self.cam.distance = self.distance
        return self.cam


class _Caption:
    """A line of text in a dark band at the top of each frame (Pillow's font)."""

    def __init__(self, height: int):
        from PIL import ImageFont

        self.size = max(10, height // 36)
        self.band = int(self.size * 1.6)
        self.font = ImageFont.load_default(size=self.size)

    def stamp(self, frame: np.ndarray, text: str) -> np.ndarray:
        from PIL import Image, ImageDraw

        frame[: self.band] = (frame[: self.band] * 0.35).astype(np.uint8)
        image = Image.fromarray(frame)
        ImageDraw.Draw(image).text(
            (self.size // 2, (self.band - self.size) // 2), text, font=self.font, fill="white"
        )
        return np.asarray(image)
