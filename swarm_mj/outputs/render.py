"""Offscreen videos of a finished run, rendered from its recorded states.

Rendering replays the record into a fresh copy of the swarm scene (EGL unless
the user chose another backend, see swarm_mj/__init__.py), so it can never
change the physics of a run. Each frame shows:

- the vehicles: the physical model's recorded poses (50 Hz); the ideal model's
  positions interpolated linearly between iterations, vehicles level;
- a coloured marker on each vehicle (a 9 cm Crazyflie is a few pixels across
  when the camera frames a 6 m swarm) and a fading trail behind it;
- the leader in gold, the highlight moving when the lead switches;
- the communication links that carried messages at that iteration (the
  record's `delivered_links`: a dropped link or a blackout shows as missing);
- the desired formation shape in light red, placed on the leader's target
  (hidden while the swarm flies single file);
- the obstacles (scene geoms), and a caption with the iteration, time and leader.

The chase camera follows the swarm's centroid and zooms to keep every vehicle in
view; the overview camera is fixed and frames the whole run. Written as H.264
MP4 through imageio-ffmpeg.

Frames are drawn by worker processes (one per core; each has its own scene and
renderer and draws every n-th frame into shared memory) while this process
feeds them to ffmpeg in order; they are the frames one process draws. On a CPU
(Mesa's llvmpipe, whose vertex work runs on one thread a process, so that a
second process uses a second core better than a second rasterizer thread) a
1280x720 frame with shadows costs 100-125 ms of CPU to draw and 13-22 ms to
encode: two cores make 13-16 frames a second of it (formation-square 16,
corridor 13), about six before.
"""

from __future__ import annotations

import multiprocessing
import os
import secrets
import shutil
import sys
import types
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_mj.common.machine import cores
from swarm_mj.common.paths import vehicle_path
from swarm_mj.planning.formations import desired_distances
from swarm_mj.planning.topology import adjacency
from swarm_mj.scenario import Scenario, ScenarioError
from swarm_mj.scenario.planners import method_attribute

CAMERAS = ("chase", "overview")
# Shadow map (texels a side): 2048 costs a CPU renderer tens of ms less per
# frame than MuJoCo's 4096, with the same look at 720p.
SHADOW_MAP = 2048
# Spacing (m) of the grid of quads the floor is drawn as (its size[2]): the
# scene's 0.1 m is the most MuJoCo draws, 40 000 quads twice a frame; 1 m gives
# the same frame (within 2 of 255 but for a few pixels) for ~50 ms less at 720p.
FLOOR_GRID = 1.0
# A shorter video is drawn in this process: the workers take ~0.5 s to start
# (~0.1 s after the first time) and a tiny video little to draw.
PARALLEL_MIN_FRAMES = 30
WORKER_SLOTS = 3  # frames in flight per worker process
SHARED_MEMORY_PREFIX = "swarm_mj_render_"  # + pid + random: see shared_memory_name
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
    workers: int | None = None,
) -> int:
    """Render `trajectory` (a `Result.trajectory` of `scenario`) to an MP4 at
    `path`; returns the number of frames. `label` goes into the caption;
    `progress`: a progress bar (on a terminal, or a worker's shared counter).

    `workers`: processes that render frames side by side (each with its own
    scene and renderer) while this one feeds the encoder; the frames are the
    same as one process draws. None: one per core, or none (frames drawn here)
    for a video of under PARALLEL_MIN_FRAMES frames and inside a worker
    process (whose siblings already keep the cores busy). 1: drawn here."""
    import imageio.v2 as imageio

    from swarm_mj.common.progress import WORK, Progress

    plan = _plan(scenario, trajectory, options, label)
    count = len(plan.times)
    workers = _worker_count(workers, count)
    bar = Progress(count, f"render {Path(path).name}", weight=WORK["frame"]) if progress else None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")  # renamed when complete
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
        if workers < 2 or not _render_in_workers(plan, writer, bar, workers):
            _render_here(plan, writer, bar)
    except BaseException:
        writer.close()
        partial.unlink(missing_ok=True)
        if bar is not None:
            bar.close()
        raise
    writer.close()
    os.replace(partial, path)
    if bar is not None:
        bar.update(count)
        bar.close()
    return count


def _worker_count(workers: int | None, frames: int) -> int:
    if workers is None:
        if frames < PARALLEL_MIN_FRAMES or multiprocessing.parent_process() is not None:
            return 1
        workers = cores()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected a positive integer or None, got {workers!r}")
    return min(workers, frames)


def shared_memory_name() -> str:
    """A new name for a render's frame block in /dev/shm, led by the process id, so
    that whoever looks there can tell this process's blocks from any other's."""
    return f"{SHARED_MEMORY_PREFIX}{os.getpid()}_{secrets.token_hex(4)}"


@dataclass
class _Plan:
    """What every frame of a video is drawn from, worked out once from the record
    (and sent as it is to each worker process, so that all draw the same)."""

    options: VideoOptions
    vehicle: str  # the vehicle MJCF
    start: np.ndarray  # (N, 3) x(0): the scene is composed there
    obstacles: tuple
    comm_range: float
    links: list  # per iteration, (L, 2) the links that carried messages
    times: np.ndarray  # (F,) s
    poses: np.ndarray  # (F, N, 7)
    iters: np.ndarray  # (F,) the planner iteration in force
    frame_active: np.ndarray  # (F, N) the vehicles in the plan
    positions: np.ndarray  # (K + 1, N, 3) x(k)
    active: np.ndarray  # (K + 1, N)
    leaders: np.ndarray  # (K,)
    targets: np.ndarray  # (K, 3) the leader's target
    single_file: np.ndarray  # (K,)
    slots: np.ndarray  # (N, 3) the formation's offsets
    shape_edges: list | None
    fixed: bool  # the shape keeps the slots' orientation
    azimuth: float  # the camera's, degrees
    elevation: float
    lookat: np.ndarray  # (F, 3) the camera's, per frame
    distance: np.ndarray  # (F,)
    name: str  # for the caption
    pace: str


def _plan(scenario: Scenario, trajectory: dict, options: VideoOptions, label: str) -> _Plan:
    times = frame_times(trajectory, options)
    poses = frame_poses(trajectory, times)
    iters = frame_iterations(trajectory, times)
    positions = np.asarray(trajectory["positions"], float)
    active = np.asarray(trajectory["active"], bool)
    slots = np.asarray(trajectory["slots"], float)
    # Vehicles in the plan at each frame: active[k + 1] is the set iteration k
    # planned for (a vehicle lost at k is already out of it).
    frame_active = active[np.minimum(iters + 1, len(active) - 1)]
    # The chase camera eases from frame to frame: its path is worked out here,
    # in order, so that any process can draw any frame.
    camera = _Camera(options.camera, poses[:, :, :3], frame_active)
    lookat = np.empty((len(times), 3))
    distance = np.empty(len(times))
    for f in range(len(times)):
        camera.at(f)
        lookat[f], distance[f] = camera.lookat, camera.distance
    return _Plan(
        options=options,
        vehicle=str(vehicle_path(scenario.swarm.vehicle)),
        start=positions[0],
        obstacles=tuple(scenario.all_obstacles),
        comm_range=scenario.swarm.comm_range,
        links=delivered_links(trajectory, scenario.swarm.comm_range),
        times=times,
        poses=poses,
        iters=iters,
        frame_active=frame_active,
        positions=positions,
        active=active,
        leaders=np.asarray(trajectory["leader"]),
        targets=np.asarray(trajectory["leader_target"], float),
        single_file=np.asarray(trajectory["single_file"], bool),
        slots=slots,
        shape_edges=_shape_edges(slots, scenario.swarm.spacing, scenario.swarm.formation),
        # Consensus holds the slots' orientation; the paper's Newton method only
        # the distances, so its shape is drawn where it best fits the swarm.
        fixed=method_attribute(scenario.planner.method, "holds_orientation", False),
        azimuth=float(camera.cam.azimuth),
        elevation=float(camera.cam.elevation),
        lookat=lookat,
        distance=distance,
        name=f"{scenario.name} {label}".strip(),
        pace="" if options.speed == 1 else f" ({options.speed:g}x)",
    )


class StillRenderer:
    """Frames of a swarm as it is now, one at a time (the RL environments'
    `rgb_array`): the video's painter on a plan of one frame, its scene
    composed once at x(0)."""

    def __init__(self, scenario: Scenario, start: np.ndarray, options: VideoOptions):
        self.scenario, self.start, self.options = scenario, np.asarray(start, float), options
        self.fixed = method_attribute(scenario.planner.method, "holds_orientation", False)
        self._painter: _Painter | None = None
        self._camera: _Camera | None = None

    def draw(self, poses, active, links, leader: int, target, single_file: bool, slots,
             time_s: float, iteration: int) -> np.ndarray:  # fmt: skip
        """The frame (height, width, 3) uint8 of `poses` (N, 7: x y z qw qx qy
        qz) with the live vehicles `active` (N,), the `links` (L, 2) that
        carried messages, the leader and its `target` (3,) and the pattern's
        `slots` (N, 3), captioned with `time_s` and `iteration`."""
        poses = np.asarray(poses, float)
        active = np.asarray(active, bool)
        if self._camera is None:  # the chase camera eases from frame to frame
            self._camera = _Camera(self.options.camera, poses[None, :, :3], active[None])
        else:
            self._camera.xyz, self._camera.live = poses[None, :, :3], active[None]
        self._camera.at(0)
        k = int(iteration)
        slots = np.asarray(slots, float)
        sw = self.scenario.swarm
        plan = _Plan(
            options=self.options,
            vehicle=str(vehicle_path(sw.vehicle)),
            start=self.start,
            obstacles=tuple(self.scenario.all_obstacles),
            comm_range=sw.comm_range,
            links=[np.asarray(links, int).reshape(-1, 2)],
            times=np.array([float(time_s)]),
            poses=poses[None],
            iters=np.array([k]),
            frame_active=active[None],
            positions=poses[None, :, :3],
            active=active[None],
            # Per-iteration arrays the painter indexes at iteration k.
            leaders=np.broadcast_to(np.int64(leader), (k + 1,)),
            targets=np.broadcast_to(np.asarray(target, float), (k + 1, 3)),
            single_file=np.broadcast_to(bool(single_file), (k + 1,)),
            slots=slots,
            shape_edges=_shape_edges(slots, sw.spacing, sw.formation),
            fixed=self.fixed,
            azimuth=float(self._camera.cam.azimuth),
            elevation=float(self._camera.cam.elevation),
            lookat=np.asarray(self._camera.lookat, float)[None],
            distance=np.array([self._camera.distance]),
            name=self.scenario.name,
            pace="",
        )
        if self._painter is None:
            self._painter = _Painter(plan)
        self._painter.plan = plan
        return self._painter.paint(0)

    def close(self) -> None:
        if self._painter is not None:
            self._painter.close()
            self._painter = None


class _Painter:
    """A scene and an offscreen renderer that draw any frame of a plan."""

    def __init__(self, plan: _Plan):
        import mujoco

        from swarm_mj.sim.scene import PALETTE, build_swarm_scene

        self.plan = plan
        options = plan.options
        scene = build_swarm_scene(Path(plan.vehicle), plan.start, plan.obstacles)
        model = scene.model
        model.vis.global_.offwidth = max(options.width, model.vis.global_.offwidth)
        model.vis.global_.offheight = max(options.height, model.vis.global_.offheight)
        model.vis.quality.offsamples = 4 if options.antialias else 0  # MSAA halves the CPU renderer
        model.vis.quality.shadowsize = SHADOW_MAP
        # The floor is drawn as a grid of quads lit at their corners, twice a frame
        # (by the headlight, then by the sun through the shadow map); the lights
        # are directional, and the texture and the shadow mapped per pixel, so
        # a coarser grid changes little but the cost.
        floor = scene.floor_geom
        model.geom_size[floor, 2] = max(model.geom_size[floor, 2], FLOOR_GRID)
        self.floor = floor
        self.data = mujoco.MjData(model)
        self.qpos_idx = scene.qpos_adr[:, None] + np.arange(7)
        n = plan.positions.shape[1]
        self.colors = np.column_stack([PALETTE[np.arange(n) % len(PALETTE)], np.ones(n)]).astype(
            np.float32
        )
        self.trail_len = max(2, int(TRAIL_S * options.fps / options.speed))
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.azimuth, self.cam.elevation = plan.azimuth, plan.elevation
        self.caption = _Caption(options.height)
        self.model = model
        self.renderer = mujoco.Renderer(
            model, height=options.height, width=options.width, max_geom=20000
        )
        # On a CPU renderer (llvmpipe, 720p, 2 cores) a frame cost 92 ms, 164 ms
        # with shadows, 282 ms with 4x multisampling too and 442 ms with MuJoCo's
        # defaults (the floor's reflection and a 4096 shadow map as well), before
        # the floor's coarser grid and its leaving the shadow map: 85-100 ms
        # with shadows now (100-125 ms of CPU, in one process).
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = options.shadows
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = options.reflection

    def paint(self, f: int, out: np.ndarray | None = None) -> np.ndarray:
        """Frame f (height, width, 3), captioned; into `out` if given."""
        import mujoco

        plan, renderer = self.plan, self.renderer
        k = int(plan.iters[f])
        self.data.qpos[self.qpos_idx] = plan.poses[f]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # the lights (and shadows) follow from it
        self.cam.lookat[:] = plan.lookat[f]
        self.cam.distance = plan.distance[f]
        renderer.update_scene(self.data, camera=self.cam)
        scn = renderer.scene
        self._floor_casts_no_shadow(scn)
        xyz = plan.poses[f, :, :3]
        live = plan.frame_active[f]
        size = 0.012 * plan.distance[f]  # markers keep their size on screen
        trail = plan.poses[max(0, f - self.trail_len) : f + 1, :, :3]
        _add_trails(scn, trail, self.colors, live, size)
        for a, b in plan.links[min(k, len(plan.links) - 1)]:
            _add(scn, mujoco.mjtGeom.mjGEOM_LINE, LINK_RGBA, a=xyz[a], b=xyz[b], width=2.0)
        if plan.shape_edges is not None and not plan.single_file[k]:
            shape = _placed_shape(
                plan.slots, xyz, live, plan.targets[k], int(plan.leaders[k]), plan.fixed
            )
            for a, b in plan.shape_edges:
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
            rgba = (*self.colors[i, :3], 0.45)
            _add(scn, mujoco.mjtGeom.mjGEOM_SPHERE, rgba, pos=xyz[i], size=size)
        lead = int(plan.leaders[k])
        _add(
            scn,
            mujoco.mjtGeom.mjGEOM_SPHERE,
            (*LEADER_RGBA[:3], 0.5),
            pos=xyz[lead],
            size=1.6 * size,
            label="leader",
        )
        frame = renderer.render(out=out)
        t = plan.times[f]
        text = f"{plan.name}    iteration {k}    t = {t:5.2f} s{plan.pace}    leader UAV {lead}"
        return self.caption.stamp(frame, text)

    def _floor_casts_no_shadow(self, scn) -> None:
        """Leave the floor out of the shadow map: nothing lies below it for it to
        shade. Drawn there, it cost an eighth of a 720p frame and shaded itself
        in spots (shadow acne: a moire where the camera looks down steeply, as
        in the first second of formation-square). MuJoCo's renderer leaves
        decorations out of the shadow map and treats them alike otherwise, so
        the floor is marked as one."""
        import mujoco

        for i in range(min(scn.ngeom, self.model.ngeom)):
            g = scn.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid == self.floor:
                g.category = mujoco.mjtCatBit.mjCAT_DECOR
                return

    def close(self) -> None:
        self.renderer.close()


def _render_here(plan: _Plan, writer, bar) -> None:
    painter = _Painter(plan)
    try:
        for f in range(len(plan.times)):
            if bar is not None:
                bar.update(f)
            writer.append_data(painter.paint(f))
    finally:
        painter.close()


class _WorkerFailed(RuntimeError):
    """A worker process could not start rendering."""


def _render_in_workers(plan: _Plan, writer, bar, workers: int) -> bool:
    """Frames drawn by `workers` processes in turn (frame f by worker f % workers),
    each into its own slots of a shared buffer, and handed to `writer` in order.
    False (and nothing written) if the workers could not start."""
    from multiprocessing import shared_memory

    options = plan.options
    count = len(plan.times)
    depth = WORKER_SLOTS  # frames in flight per worker
    shape = (workers * depth, options.height, options.width, 3)
    size = int(np.prod(shape))
    if os.path.isdir("/dev/shm") and shutil.disk_usage("/dev/shm").free < 2 * size:
        return _unavailable("/dev/shm is nearly full")  # writing to a full one is SIGBUS
    try:
        block = shared_memory.SharedMemory(name=shared_memory_name(), create=True, size=size)
    except OSError as exc:
        return _unavailable(exc)
    # llvmpipe starts a rasterizer thread per core in each process: split the cores.
    threads = os.environ.get("LP_NUM_THREADS") or str(max(1, cores() // workers))
    context = _context()
    procs, conns = [], []
    try:
        try:
            for w in range(workers):
                ours, theirs = context.Pipe()
                proc = context.Process(
                    target=_render_worker,
                    args=(plan, block.name, shape, threads, theirs),
                    name=f"swarm-mj render {w}",
                    daemon=True,
                )
                with _caller_script_hidden():
                    proc.start()
                theirs.close()
                procs.append(proc)
                conns.append(ours)
            for conn in conns:
                message = _receive(conn)
                if message[0] != "ready":
                    raise _WorkerFailed(message[1].strip().splitlines()[-1])
        except (OSError, AssertionError, _WorkerFailed) as exc:
            # No processes here (a daemon's child, a sandbox) or no renderer in
            # them: the frames are drawn in this process instead.
            return _unavailable(exc)
        frames = _mapped(block, shape)

        def slot(f: int) -> int:
            return (f % workers) * depth + (f // workers) % depth

        for f in range(min(count, workers * depth)):
            _send(conns[f % workers], (f, slot(f)))
        for f in range(count):
            if bar is not None:
                bar.update(f)
            message = _receive(conns[f % workers])
            if message != ("done", f):
                raise RuntimeError(f"rendering frame {f} failed in a worker process:\n{message[1]}")
            writer.append_data(frames[slot(f)])
            if f + workers * depth < count:
                _send(conns[f % workers], (f + workers * depth, slot(f)))
        for conn in conns:
            _send(conn, None)  # done: close the renderer and exit
        for proc in procs:
            proc.join(timeout=10)
    finally:
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for conn in conns:
            conn.close()
        # Unmapped once the last view of it has gone (see _mapped).
        block.unlink()
    return True


def _send(conn, task) -> None:
    """Hand a worker a task. One that has exited (a frame failed in it) is
    found out when its frame is awaited: its last message, the error, is
    still in the pipe."""
    try:
        conn.send(task)
    except (BrokenPipeError, ConnectionResetError):
        pass


def _unavailable(reason) -> bool:
    warnings.warn(
        f"render: no worker processes ({reason}); the frames are drawn in one process",
        RuntimeWarning,
        stacklevel=4,  # the caller of render_video
    )
    return False


class _Mapping:
    """An array interface onto a shared memory block that keeps the block (and
    its mapping) alive for as long as an array made from it: numpy keeps the
    block's memoryview, not a buffer export, so closing the block under a view
    would leave it pointing at unmapped memory (an exception's traceback can
    hold a view of a frame past the render)."""

    def __init__(self, block, shape: tuple):
        self.block = block
        self.__array_interface__ = {
            "shape": shape,
            "typestr": "|u1",
            "data": (np.frombuffer(block.buf, np.uint8).ctypes.data, False),
            "version": 3,
        }


def _mapped(block, shape: tuple) -> np.ndarray:
    return np.asarray(_Mapping(block, shape))


@contextmanager
def _caller_script_hidden():
    """A started worker imports the caller's main script again (multiprocessing's
    "spawn" and "forkserver" do, for pickled functions defined there): a script
    without a main guard would run anew in each worker up to its render_video
    call. The workers need nothing of it, so it is left out of what they get."""
    main = sys.modules["__main__"]
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        sys.modules["__main__"] = main


def _context():
    """Worker processes forked from a server that has imported this module: they
    start in a fraction of a second (after the server's first start)."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])  # not mujoco: no GL state before a fork
    return context


def _receive(conn):
    """The next message of a worker; ("error", text) when it died without one."""
    try:
        return conn.recv()
    except (EOFError, OSError):
        return ("error", "the worker process exited")


def _render_worker(plan: _Plan, block_name: str, shape: tuple, threads: str, conn) -> None:
    """A worker process: draws the frames it is sent into the shared buffer."""
    import signal
    import traceback

    # Ctrl-C reaches the whole process group: the parent alone handles it (and
    # ends this process), so that it leaves no traceback here.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["LP_NUM_THREADS"] = threads  # read when the first GL context is made
    from multiprocessing import shared_memory

    painter = None
    try:
        frames = _mapped(shared_memory.SharedMemory(name=block_name), shape)
        painter = _Painter(plan)
        conn.send(("ready",))
        while (task := conn.recv()) is not None:
            f, s = task
            painter.paint(f, frames[s])
            conn.send(("done", f))
    except (EOFError, BrokenPipeError):
        pass  # the parent has gone
    except BaseException:
        try:
            conn.send(("error", traceback.format_exc()))
        except OSError:
            pass
    finally:
        if painter is not None:
            painter.close()


def delivered_links(trajectory: dict, comm_range: float) -> list[np.ndarray]:
    """Per planner iteration, the links (i, j), i < j, that carried messages
    (after link drops and blackouts), from the record. A record saved before
    swarm-mj kept them has only their count: its links are the disk graph of
    the measured x(k), as the planner computed it before any drop."""
    counts = np.asarray(trajectory["links_up"], dtype=np.int64)
    if "delivered_links" in trajectory:
        pairs = np.asarray(trajectory["delivered_links"], dtype=np.int64).reshape(-1, 2)
        return np.split(pairs, np.cumsum(counts)[:-1]) if counts.size else []
    positions, active = trajectory["positions"], trajectory["active"]
    out = []
    for k in range(counts.size):
        live = active[min(k + 1, len(active) - 1)]
        iu, ju = np.nonzero(np.triu(adjacency(positions[k], comm_range, live)))
        out.append(np.stack([iu, ju], axis=1))
    return out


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


_EYE = np.eye(3).ravel()
_ZERO = np.zeros(3)


def _add(scn, kind, rgba, *, pos=None, size=None, a=None, b=None, width=None, label="") -> None:
    """Append one decoration geom to the scene (silently dropped when it is full)."""
    import mujoco

    if scn.ngeom >= scn.maxgeom:
        return
    g = scn.geoms[scn.ngeom]
    scn.ngeom += 1
    rgba = np.asarray(rgba, dtype=np.float32)
    if a is None:
        mujoco.mjv_initGeom(g, kind, np.full(3, size), np.asarray(pos, float), _EYE, rgba)
    else:
        mujoco.mjv_initGeom(g, kind, _ZERO, _ZERO, _EYE, rgba)
        mujoco.mjv_connector(g, kind, width, np.asarray(a, float), np.asarray(b, float))
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    g.label = label


def _add_trails(scn, trail: np.ndarray, colors, live: np.ndarray, size: float) -> None:
    """Fading capsules along the last (T, N, 3) positions of each live vehicle."""
    import mujoco

    segments = len(trail) - 1
    step = max(1, -(-segments // TRAIL_SEGMENTS))
    starts = np.arange(0, segments, step)
    ends = np.minimum(starts + step, segments)
    vehicles = np.flatnonzero(live)
    # A vehicle that has not moved over a segment leaves no capsule there.
    still = np.isclose(trail[starts][:, vehicles], trail[ends][:, vehicles]).all(axis=2)
    for j, (s, e) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        alpha = 0.7 * (s + step) / max(segments, 1)
        for v, i in enumerate(vehicles.tolist()):
            if still[j, v]:
                continue
            _add(
                scn,
                mujoco.mjtGeom.mjGEOM_CAPSULE,
                (*colors[i, :3], alpha),
                a=trail[s, i],
                b=trail[e, i],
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
        """Caption `frame` in place (and return it)."""
        from PIL import Image, ImageDraw

        frame[: self.band] = (frame[: self.band] * 0.35).astype(np.uint8)
        # The text is drawn on the rows it can reach (the band, and a line below
        # for safety), not on a copy of the whole frame.
        strip = frame[: self.band + self.size]
        image = Image.fromarray(strip)
        ImageDraw.Draw(image).text(
            (self.size // 2, (self.band - self.size) // 2), text, font=self.font, fill="white"
        )
        strip[:] = np.asarray(image)
        return frame
