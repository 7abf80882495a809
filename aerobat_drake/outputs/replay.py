"""Meshcat replay of a run: the robot and one arrow per aerodynamic strip, recorded into one animation.

`add_visualization` adds Drake's `MeshcatVisualizer` on the Aerobat's SceneGraph and a
`ForceArrowVisualizer` fed by `IndicialAero`'s per-strip forces and bound-vortex segments; both publish at
`VisualizationConfig.publish_period` and record every publish (with its context time) into the Meshcat
animation. `save_replay` ends the recording, places the camera on the body's path, and writes
`Meshcat.StaticHtml()`, a self-contained HTML replay, atomically.

Camera (`VisualizationConfig.camera`): Meshcat's camera orbits a target point that a recording cannot move
(`Meshcat.SetCameraTarget` sends one `set_target` message; the animation keys only transforms and
properties of scene-tree paths, and the orbit controls re-aim the camera at that fixed point every frame).
So "follow" keeps the camera and its target fixed, looking at the body's first position p_WB(0) from
`camera_offset`, and moves the world-fixed part of the scene instead: every frame of the animation gives
/drake (robot, arrows, trail, the path to follow) and Meshcat's /Grid and /Axes the translation
p_WB(0) − p_WB(t), so the body stays at the target (the centre of the view, and the point the mouse orbits
about) while the grid moves past it; at t = 0 the scene is in world coordinates. "frame_path" moves
nothing: the camera looks at the middle of the whole path from `camera_offset`'s direction, far enough
back to see all of it.

Arrow geometry: strip i's arrow starts at its quarter-chord point Q (the midpoint of its bound-vortex
segment, where `IndicialAero` applies the force) and ends at Q + k·F_W, k = `force_scale` (m/N). In Meshcat
each arrow is a frame A at Q whose +z axis is along F (`arrow_pose`), holding a unit-length arrow (shaft,
and a cone head of `HEAD_FRACTION` of the length) that is scaled by the length |F|·k along z.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, MeshcatCone, MeshcatVisualizer, MeshcatVisualizerParams, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem

from aerobat_drake.aero.indicial_aero import IndicialAero
from aerobat_drake.config import ConfigError, check_choice, check_length, check_positive, check_range, validate
from aerobat_drake.io import write_with
from aerobat_drake.robot.plant import AerobatPlant

HEAD_FRACTION = 0.25
"""Share of an arrow's length taken by its cone head."""
MIN_ARROW_LENGTH = 1e-6
"""Length drawn for a zero force, m (a zero scale would make the arrow's transform singular)."""
FORCE_ARROW_PREFIX = "/drake/aero_forces"
"""Meshcat path under which the force arrows live (the robot is under /drake/visualizer)."""
TRAIL_PATH = "/drake/body_trail"
"""Meshcat path of the body's path drawn by `save_replay`."""
PATH_LINE = "/drake/path_to_follow"
"""Meshcat path of the path a flight follows (a scenario's `path`), drawn by `save_replay`."""
FOLLOWED_SCENE_PATHS = ("/drake", "/Grid", "/Axes")
"""The world-fixed parts of the scene tree, moved together by the "follow" camera."""
CAMERAS = ("follow", "frame_path")
"""Choices of `VisualizationConfig.camera`."""


@dataclasses.dataclass
class VisualizationConfig:
    """The Meshcat replay: publish rate, force-arrow scale and look, recording."""

    publish_period: float = 1.0 / 200.0
    """Period of the robot's and the arrows' publishes and of the recorded frames, s (20 frames per 10 Hz
    flap cycle)."""
    force_scale: float = 0.5
    """Length of a force arrow per newton of strip force, m/N (a strip's peak force in flight is about
    0.2 N, i.e. 0.1 m, half the wing's semi-span)."""
    arrow_rgba: list[float] = dataclasses.field(default_factory=lambda: [0.85, 0.15, 0.1, 1.0])
    """Colour of the force arrows (red, green, blue, alpha in [0, 1])."""
    arrow_radius: float = 1.5e-3
    """Radius of an arrow's shaft, m (the head's base radius is 2.5 times it)."""
    record: bool = True
    """Record every publish into the Meshcat animation (needed for `save_replay`)."""
    camera: str = "follow"
    """The replay's camera (see the module's docstring): "follow" keeps the body at the centre of the view
    throughout; "frame_path" shows the body's whole path from a fixed camera."""
    camera_offset: list[float] = dataclasses.field(default_factory=lambda: [0.3, -0.8, 0.25])
    """Position of the camera relative to the point it looks at, in W, m: the body ("follow"; from its right
    side, a little ahead and above) or the middle of the path ("frame_path", moved further out along the
    same direction as far as the path needs)."""

    def validate(self, path: str) -> None:
        check_range(f"{path}.publish_period", self.publish_period, 1e-4, 1.0)
        check_positive(f"{path}.force_scale", self.force_scale)
        check_length(f"{path}.arrow_rgba", self.arrow_rgba, 4)
        for k, value in enumerate(self.arrow_rgba):
            check_range(f"{path}.arrow_rgba[{k}]", value, 0.0, 1.0)
        check_range(f"{path}.arrow_radius", self.arrow_radius, 1e-5, 0.05)
        check_choice(f"{path}.camera", self.camera, CAMERAS)
        check_length(f"{path}.camera_offset", self.camera_offset, 3)
        if not 0.05 <= float(np.linalg.norm(self.camera_offset)) <= 50.0:
            raise ConfigError(f"{path}.camera_offset = {list(self.camera_offset)!r} is invalid: its length must "
                              "lie in [0.05, 50] m")

    @property
    def frames_per_second(self) -> float:
        """Frame rate of the recording: 1/publish_period, raised by one part in 10⁹ because MeshcatAnimation
        numbers frames by floor(t·fps), and a publish time k·period can round just below k/fps in binary
        (at 1/200 s, 42 of the first 2000 frames would be overwritten by their predecessor)."""
        return (1.0 + 1e-9) / self.publish_period


def arrow_pose(p_WQ, f_W, force_scale: float) -> tuple[RigidTransform, float]:
    """The pose X_WA of an arrow frame at the point Q (m, in W) whose +z axis is along the force f_W (N), and
    the arrow's length |f_W|·force_scale (m). A zero force gives the identity orientation and length 0."""
    p_WQ, f_W = np.asarray(p_WQ, dtype=float), np.asarray(f_W, dtype=float)
    magnitude = float(np.linalg.norm(f_W))
    if magnitude > 1e-10:
        R_WA = RotationMatrix.MakeFromOneVector(f_W, 2)
    else:
        R_WA = RotationMatrix()
    return RigidTransform(R_WA, p_WQ), magnitude * force_scale


def quarter_chord_points(strip_bound_vortex_W: np.ndarray) -> np.ndarray:
    """(..., N, 3) midpoints of the strips' bound-vortex segments (their quarter-chord points), from the
    (..., 6N) layout of `IndicialAero`'s strip_bound_vortex_W (per strip: end 0 xyz, end 1 xyz), m."""
    ends = np.asarray(strip_bound_vortex_W, dtype=float)
    ends = ends.reshape(*ends.shape[:-1], -1, 2, 3)
    return 0.5 * (ends[..., 0, :] + ends[..., 1, :])


class ForceArrowVisualizer(LeafSystem):
    """Draws one Meshcat arrow per aerodynamic strip, from its quarter-chord point along its force.

    Input ports:
        strip_force_W: (3N,) each strip's force in W, N (`IndicialAero.get_strip_force_output_port()`).
        strip_bound_vortex_W: (6N,) each strip's bound-vortex end points in W, m
            (`IndicialAero.get_bound_vortex_output_port()`); their midpoint is the quarter-chord point.

    On initialization it (re)creates the arrows under `prefix`; on every periodic publish it sets each
    arrow's pose and length, passing the context time as `time_in_recording` (recorded if the Meshcat is
    recording). It keeps no state.
    """

    def __init__(self, meshcat: Meshcat, strip_names, config: VisualizationConfig | None = None,
                 prefix: str = FORCE_ARROW_PREFIX):
        super().__init__()
        self.config = config if config is not None else VisualizationConfig()
        validate(self.config, "visualization")
        self._meshcat = meshcat
        self._prefix = prefix.rstrip("/")
        self._names = tuple(strip_names)
        n = len(self._names)
        if n == 0:
            raise ValueError("ForceArrowVisualizer needs at least one strip name")
        self.set_name("force_arrow_visualizer")
        self._force = self.DeclareVectorInputPort("strip_force_W", 3 * n)
        self._vortex = self.DeclareVectorInputPort("strip_bound_vortex_W", 6 * n)
        self.DeclareInitializationPublishEvent(self._initialize)
        self.DeclarePeriodicPublishEvent(self.config.publish_period, 0.0, self._publish)

    def get_strip_force_input_port(self):
        return self._force

    def get_strip_bound_vortex_input_port(self):
        return self._vortex

    def arrow_path(self, strip: int) -> str:
        """Meshcat path of strip `strip`'s arrow frame A (its child "arrow" carries the length scale)."""
        return f"{self._prefix}/{self._names[strip]}"

    def arrow_poses(self, context) -> list[tuple[RigidTransform, float]]:
        """(X_WA, length in m) of every strip's arrow at `context` (what a publish draws)."""
        forces = self._force.Eval(context).reshape(-1, 3)
        points = quarter_chord_points(self._vortex.Eval(context))
        return [arrow_pose(p, f, self.config.force_scale) for p, f in zip(points, forces)]

    def _initialize(self, context) -> EventStatus:
        cfg = self.config
        rgba = Rgba(*cfg.arrow_rgba)
        shaft = 1.0 - HEAD_FRACTION
        self._meshcat.Delete(self._prefix)
        for k in range(len(self._names)):
            arrow = f"{self.arrow_path(k)}/arrow"
            self._meshcat.SetObject(f"{arrow}/shaft", Cylinder(cfg.arrow_radius, shaft), rgba)
            self._meshcat.SetTransform(f"{arrow}/shaft", RigidTransform([0.0, 0.0, 0.5 * shaft]))
            self._meshcat.SetObject(f"{arrow}/head", MeshcatCone(HEAD_FRACTION, 2.5 * cfg.arrow_radius,
                                                                  2.5 * cfg.arrow_radius), rgba)
            # The cone's apex is at its frame's origin and it opens along +z: flip it onto the tip.
            self._meshcat.SetTransform(f"{arrow}/head", RigidTransform(RotationMatrix.MakeXRotation(math.pi),
                                                                       [0.0, 0.0, 1.0]))
        return EventStatus.Succeeded()

    def _publish(self, context) -> EventStatus:
        t = context.get_time()
        for k, (X_WA, length) in enumerate(self.arrow_poses(context)):
            path = self.arrow_path(k)
            self._meshcat.SetTransform(path, X_WA, time_in_recording=t)
            self._meshcat.SetProperty(f"{path}/arrow", "scale", [1.0, 1.0, max(length, MIN_ARROW_LENGTH)],
                                      time_in_recording=t)
        return EventStatus.Succeeded()


@dataclasses.dataclass
class ReplayVisualizers:
    """Handles returned by `add_visualization`."""

    meshcat: Meshcat
    robot: MeshcatVisualizer
    """Drake's MeshcatVisualizer of the plant's illustration geometry."""
    force_arrows: ForceArrowVisualizer
    config: VisualizationConfig


def add_visualization(builder: DiagramBuilder, aerobat: AerobatPlant, aero: IndicialAero | None,
                      meshcat: Meshcat, config: VisualizationConfig | None = None) -> ReplayVisualizers:
    """Adds the robot's MeshcatVisualizer and (if `aero` is given) the force arrows to `builder`, both
    publishing every `config.publish_period`, and starts the Meshcat recording if `config.record`.

    `aero`'s strip_force_W and strip_bound_vortex_W outputs are connected to the arrows; call before
    `builder.Build()`.
    """
    config = config if config is not None else VisualizationConfig()
    validate(config, "visualization")
    robot = MeshcatVisualizer.AddToBuilder(builder, aerobat.scene_graph, meshcat,
                                           MeshcatVisualizerParams(publish_period=config.publish_period))
    arrows = None
    if aero is not None:
        arrows = builder.AddSystem(ForceArrowVisualizer(meshcat, aero.strips.names, config))
        builder.Connect(aero.get_strip_force_output_port(), arrows.get_strip_force_input_port())
        builder.Connect(aero.get_bound_vortex_output_port(), arrows.get_strip_bound_vortex_input_port())
    if config.record:
        meshcat.StartRecording(config.frames_per_second, set_visualizations_while_recording=True)
    return ReplayVisualizers(meshcat, robot, arrows, config)


def save_replay(meshcat: Meshcat, visualizers: ReplayVisualizers | None, path: str | Path,
                trail_W: np.ndarray | None = None, trail_times: np.ndarray | None = None,
                path_W: np.ndarray | None = None) -> Path:
    """Stops the recording, places the camera on the body's path, publishes the recording as the Meshcat
    animation, and writes the self-contained HTML replay (`Meshcat.StaticHtml()`) to `path` atomically.

    Args:
        visualizers: the handles of `add_visualization` (None: whatever `meshcat` recorded, and the default
            VisualizationConfig).
        trail_W: optional (K, 3) path of the body in W, m: drawn as a static line (the whole flight), and
            what the camera follows or frames (`config.camera`; without it, Meshcat's default camera).
        trail_times: (K,) increasing sample times of `trail_W`, s; needed by the "follow" camera.
        path_W: optional (N, 3) points along the path the flight follows, in W, m: drawn as a static red line
            (moved with the scene by the "follow" camera, as the trail is).

    Raises:
        ValueError: if `visualizers` was set up with `record = False` (the replay would be a still image),
            `trail_W` has the wrong shape, or the "follow" camera has no `trail_times` of K times.
    """
    if visualizers is not None and not visualizers.config.record:
        raise ValueError("save_replay: the visualization was added with record = False, so there is no "
                         "animation to save")
    config = visualizers.config if visualizers is not None else VisualizationConfig()
    meshcat.StopRecording()
    if path_W is not None:
        path_W = np.asarray(path_W, dtype=float)
        if path_W.ndim != 2 or path_W.shape[1] != 3 or len(path_W) < 2:
            raise ValueError(f"path_W must have shape (N >= 2, 3), got {path_W.shape}")
        meshcat.SetLine(PATH_LINE, np.ascontiguousarray(path_W.T), line_width=2.0, rgba=Rgba(0.85, 0.15, 0.1, 1.0))
    if trail_W is not None:
        trail_W = np.asarray(trail_W, dtype=float)
        if trail_W.ndim != 2 or trail_W.shape[1] != 3 or len(trail_W) < 2:
            raise ValueError(f"trail_W must have shape (K >= 2, 3), got {trail_W.shape}")
        meshcat.SetLine(TRAIL_PATH, np.ascontiguousarray(trail_W.T), line_width=2.0, rgba=Rgba(0.1, 0.3, 0.8, 1.0))
        if config.camera == "follow":
            follow_body(meshcat, trail_W, trail_times, config.camera_offset)
        else:
            frame_path(meshcat, trail_W, config.camera_offset)
    meshcat.PublishRecording()
    html = meshcat.StaticHtml()
    return write_with(path, lambda temporary: Path(temporary).write_text(html))


def follow_body(meshcat: Meshcat, p_WB: np.ndarray, times: np.ndarray | None, camera_offset) -> None:
    """The "follow" camera: the camera at p_WB(0) + camera_offset looking at p_WB(0), and in every frame of
    the recording (from 0 to that of the last time) the translation p_WB(0) − p_WB(t) of each of
    FOLLOWED_SCENE_PATHS (p_WB interpolated linearly at the frame's time, held beyond the samples); the
    scene is left at the last frame's translation, as the robot is left at its last pose.

    Args:
        p_WB: (K, 3) the body's positions in W, m, at `times` (K increasing times, s).
    """
    if times is None or np.shape(times) != (len(p_WB),) or np.any(np.diff(times) <= 0):
        raise ValueError(f"the follow camera needs the trail's {len(p_WB)} increasing sample times (trail_times)")
    recording = meshcat.get_mutable_recording()
    frames = np.arange(recording.frame(float(times[-1])) + 1)
    t = frames / recording.frames_per_second()
    p_WB_frames = np.column_stack([np.interp(t, times, p_WB[:, i]) for i in range(3)])
    origin = p_WB[0]
    for frame, p in zip(frames, p_WB_frames):
        X_WS = RigidTransform(origin - p)  # the scene's placement that draws the body at `origin`
        for scene_path in FOLLOWED_SCENE_PATHS:
            recording.SetTransform(int(frame), scene_path, X_WS)
    for scene_path in FOLLOWED_SCENE_PATHS:
        meshcat.SetTransform(scene_path, RigidTransform(origin - p_WB_frames[-1]))
    meshcat.SetCameraPose(origin + np.asarray(camera_offset, dtype=float), origin)


def frame_path(meshcat: Meshcat, p_WB: np.ndarray, camera_offset, body_radius: float = 0.25) -> None:
    """The "frame_path" camera: looks at the middle of the (K, 3) path p_WB's bounding box from the direction
    of `camera_offset`, at its length or further, far enough that a sphere around the box (grown by
    `body_radius`, m, the robot's half span and arrows) fits Meshcat's default field of view."""
    low, high = p_WB.min(axis=0), p_WB.max(axis=0)
    centre, radius = 0.5 * (low + high), 0.5 * float(np.linalg.norm(high - low)) + body_radius
    half_fov = math.radians(Meshcat.PerspectiveCamera().fov) / 2  # vertical; the view is wider than high
    offset = np.asarray(camera_offset, dtype=float)
    distance = max(float(np.linalg.norm(offset)), 1.1 * radius / math.sin(half_fov))
    meshcat.SetCameraPose(centre + distance * offset / np.linalg.norm(offset), centre)
