"""Meshcat replay: the arrow geometry against hand-computed cases, and a short free flight whose recorded
animation (read back from the StaticHtml file) draws every strip's force from its quarter-chord point and
keeps the body at the camera's target; the camera that frames a whole path sees all of it."""

import base64
import math
import re
import struct

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, MatrixGain, Multiplexer

from aerobat_drake.aero.indicial_aero import add_indicial_aero
from aerobat_drake.config import ConfigError, validate
from aerobat_drake.outputs.replay import (
    FOLLOWED_SCENE_PATHS,
    FORCE_ARROW_PREFIX,
    MIN_ARROW_LENGTH,
    TRAIL_PATH,
    ForceArrowVisualizer,
    ReplayVisualizers,
    VisualizationConfig,
    add_visualization,
    arrow_pose,
    quarter_chord_points,
    save_replay,
)
from aerobat_drake.robot.generator import Generator
from aerobat_drake.robot.plant import WING_BODIES, add_aerobat
from aerobat_drake.robot.regulators import RegulatorActuators
from aerobat_drake.scenario import InitialCondition, Scenario


# ----- a minimal MessagePack reader for the messages that Meshcat embeds in its StaticHtml
def _unpack(data: bytes, i: int = 0):
    """(value, next offset) of the MessagePack item at data[i] (the subset Meshcat writes)."""
    b = data[i]
    i += 1

    def take(n):
        return data[i:i + n], i + n

    if b <= 0x7F:
        return b, i
    if b >= 0xE0:
        return b - 0x100, i
    if 0x80 <= b <= 0x8F or b in (0xDE, 0xDF):
        if b <= 0x8F:
            n = b & 0x0F
        else:
            size = 2 if b == 0xDE else 4
            n, i = int.from_bytes(data[i:i + size], "big"), i + size
        out = {}
        for _ in range(n):
            key, i = _unpack(data, i)
            out[key], i = _unpack(data, i)
        return out, i
    if 0x90 <= b <= 0x9F or b in (0xDC, 0xDD):
        if b <= 0x9F:
            n = b & 0x0F
        else:
            size = 2 if b == 0xDC else 4
            n, i = int.from_bytes(data[i:i + size], "big"), i + size
        out = []
        for _ in range(n):
            item, i = _unpack(data, i)
            out.append(item)
        return out, i
    if 0xA0 <= b <= 0xBF or b in (0xD9, 0xDA, 0xDB):
        if b <= 0xBF:
            n = b & 0x1F
        else:
            size = {0xD9: 1, 0xDA: 2, 0xDB: 4}[b]
            n, i = int.from_bytes(data[i:i + size], "big"), i + size
        return data[i:i + n].decode(), i + n
    if b in (0xC4, 0xC5, 0xC6):
        size = {0xC4: 1, 0xC5: 2, 0xC6: 4}[b]
        n, i = int.from_bytes(data[i:i + size], "big"), i + size
        return data[i:i + n], i + n
    if b in (0xC7, 0xC8, 0xC9):
        size = {0xC7: 1, 0xC8: 2, 0xC9: 4}[b]
        n, i = int.from_bytes(data[i:i + size], "big"), i + size + 1
        return data[i:i + n], i + n
    if 0xD4 <= b <= 0xD8:
        n = 1 << (b - 0xD4)
        return data[i + 1:i + 1 + n], i + 1 + n
    fixed = {0xC0: None, 0xC2: False, 0xC3: True}
    if b in fixed:
        return fixed[b], i
    formats = {0xCA: ">f", 0xCB: ">d", 0xCC: ">B", 0xCD: ">H", 0xCE: ">I", 0xCF: ">Q",
               0xD0: ">b", 0xD1: ">h", 0xD2: ">i", 0xD3: ">q"}
    raw, i = take(struct.calcsize(formats[b]))
    return struct.unpack(formats[b], raw)[0], i


def _messages(html: str) -> list:
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [_unpack(base64.b64decode(blob))[0] for blob in blobs]


def _tracks(messages) -> dict[str, dict[str, dict[int, list[float]]]]:
    """path → track name (".position", ".quaternion", ".scale") → {frame: value} of the animation."""
    (animation,) = [m for m in messages if isinstance(m, dict) and m.get("type") == "set_animation"]
    out = {}
    for entry in animation["animations"]:
        out[entry["path"]] = {track["name"]: {key["time"]: key["value"] for key in track["keys"]}
                              for track in entry["clip"]["tracks"]}
    return out


# ----- the arrow geometry
def test_arrow_pose_points_along_the_force_with_length_scale_times_magnitude():
    p_WQ, f_W = np.array([1.0, 2.0, 3.0]), np.array([0.0, 3.0, 4.0])
    X_WA, length = arrow_pose(p_WQ, f_W, force_scale=0.1)
    assert length == pytest.approx(0.5)
    np.testing.assert_allclose(X_WA.translation(), p_WQ)
    np.testing.assert_allclose(X_WA.rotation().matrix()[:, 2], [0.0, 0.6, 0.8], atol=1e-15)
    # The arrow's tip, (0, 0, length) in A, is Q + k·F.
    np.testing.assert_allclose(X_WA @ np.array([0.0, 0.0, length]), [1.0, 2.3, 3.4], atol=1e-15)
    assert X_WA.rotation().IsValid()


def test_arrow_pose_straight_down_and_zero_force():
    X_WA, length = arrow_pose([0.0, 0.0, 0.0], [0.0, 0.0, -2.0], force_scale=0.25)
    assert length == pytest.approx(0.5)
    np.testing.assert_allclose(X_WA.rotation().matrix()[:, 2], [0.0, 0.0, -1.0], atol=1e-15)
    X_WA, length = arrow_pose([0.1, 0.2, 0.3], np.zeros(3), force_scale=0.25)
    assert length == 0.0
    assert X_WA.rotation().IsExactlyIdentity()


def test_quarter_chord_points_are_the_segment_midpoints():
    ends = np.array([[0.0, 0.0, 0.0, 0.2, 0.4, 0.6], [1.0, 1.0, 1.0, 1.0, 3.0, 1.0]]).ravel()
    np.testing.assert_allclose(quarter_chord_points(ends), [[0.1, 0.2, 0.3], [1.0, 2.0, 1.0]])
    log = np.stack([ends, 2 * ends])  # (K, 6N) rows
    assert quarter_chord_points(log).shape == (2, 2, 3)
    np.testing.assert_allclose(quarter_chord_points(log)[1], 2 * quarter_chord_points(ends))


@pytest.mark.parametrize("field, value, message", [
    ("publish_period", 0.0, r"visualization\.publish_period"),
    ("force_scale", -1.0, r"visualization\.force_scale"),
    ("arrow_rgba", [1.0, 0.0, 0.0], r"visualization\.arrow_rgba"),
    ("arrow_rgba", [1.0, 0.0, 2.0, 1.0], r"visualization\.arrow_rgba\[2\]"),
    ("arrow_radius", 0.0, r"visualization\.arrow_radius"),
    ("camera", "orbit", r"visualization\.camera = 'orbit' .* one of \['follow', 'frame_path'\]"),
    ("camera_offset", [0.0, -1.0], r"visualization\.camera_offset"),
    ("camera_offset", [0.0, 0.0, 0.0], r"visualization\.camera_offset = \[0\.0, 0\.0, 0\.0\] .* length"),
])
def test_bad_config_names_the_field(field, value, message):
    config = VisualizationConfig(**{field: value})
    with pytest.raises(ConfigError, match=message):
        validate(config, "visualization")


def test_recording_frame_numbers_do_not_collide_at_the_default_period():
    config = VisualizationConfig()
    fps = config.frames_per_second
    frames = [math.floor(k * config.publish_period * fps) for k in range(20000)]
    assert frames == list(range(20000))
    assert fps == pytest.approx(200.0, rel=1e-8)


# ----- a short free flight with the replay
DURATION = 0.05


def _free_flight(meshcat: Meshcat, config: VisualizationConfig):
    """Plant, generator, held regulators and aerodynamics (the structure of diagram.build_diagram), with
    the visualization and logs of the strips' forces and bound vortices; flies DURATION from 2 m/s."""
    scenario = Scenario(duration=DURATION, initial=InitialCondition(velocity=[2.0, 0.0, 0.0]))
    builder = DiagramBuilder()
    aerobat = add_aerobat(builder, scenario.plant)
    plant = aerobat.plant
    generator = builder.AddSystem(Generator(scenario.generator))
    regulators = builder.AddSystem(RegulatorActuators(scenario.regulators))
    commands = builder.AddSystem(ConstantVectorSource(np.asarray(scenario.regulator_commands)))
    builder.Connect(commands.get_output_port(), regulators.get_commanded_lengths_input_port())
    mux = builder.AddSystem(Multiplexer([4, 12]))
    builder.Connect(generator.get_crank_desired_state_output_port(), mux.get_input_port(0))
    builder.Connect(regulators.get_state_output_port(), mux.get_input_port(1))
    to_desired = builder.AddSystem(MatrixGain(aerobat.desired_state_from_commands()))
    builder.Connect(mux.get_output_port(), to_desired.get_input_port())
    builder.Connect(to_desired.get_output_port(), plant.get_desired_state_input_port(aerobat.model_instance))
    aero = add_indicial_aero(builder, plant, scenario.aero, geometry=aerobat.geometry)
    # (The wind input is left unconnected: still air.)
    logs = {"strip_force_W": LogVectorOutput(aero.get_strip_force_output_port(), builder, 1e-3),
            "strip_bound_vortex_W": LogVectorOutput(aero.get_bound_vortex_output_port(), builder, 1e-3),
            "plant_state": LogVectorOutput(plant.get_state_output_port(), builder, 1e-3)}
    visualizers = add_visualization(builder, aerobat, aero, meshcat, config)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    lengths = np.asarray(scenario.initial.regulator_lengths)
    aerobat.set_posture(plant_context, scenario.generator.initial_crank_angle, lengths, scenario.generator.crank_rate)
    regulators.set_state(regulators.GetMyMutableContextFromRoot(root), lengths)
    aerobat.set_body_state(plant_context, RigidTransform(), SpatialVelocity(np.zeros(3), [2.0, 0.0, 0.0]))
    simulator.Initialize()
    simulator.AdvanceTo(DURATION)
    data = {name: logger.FindLog(root) for name, logger in logs.items()}
    out = {name: (log.sample_times(), log.data()) for name, log in data.items()}
    out["p_WB"] = (out["plant_state"][0], aerobat.body_history(out["plant_state"][1]).p_WB)
    return visualizers, aero, out


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    config = VisualizationConfig()
    visualizers, aero, logs = _free_flight(meshcat, config)
    times, p_WB = logs["p_WB"]
    path = save_replay(meshcat, visualizers, tmp_path_factory.mktemp("replay") / "replay.html", trail_W=p_WB,
                       trail_times=times)
    html = path.read_text()
    return {"html": html, "messages": _messages(html), "visualizers": visualizers, "aero": aero, "logs": logs,
            "config": config}


def test_replay_contains_the_robot_and_every_strip_arrow_in_one_animation(replay):
    tracks = _tracks(replay["messages"])
    arrows = replay["visualizers"].force_arrows
    strip_names = replay["aero"].strips.names
    assert len(strip_names) == 16
    for k, name in enumerate(strip_names):
        assert arrows.arrow_path(k) == f"{FORCE_ARROW_PREFIX}/{name}"
        assert {".position", ".quaternion"} <= set(tracks[arrows.arrow_path(k)])
        assert ".scale" in tracks[f"{arrows.arrow_path(k)}/arrow"]
    robot_paths = [p for p in tracks if p.startswith("/drake/visualizer/")]
    for body in ("body",) + WING_BODIES:
        assert any(p.endswith(f"/{body}") for p in robot_paths), body
    # One frame per publish, numbered 0, 1, 2, ... (none overwritten by a rounding of the frame time), the
    # same frames for the robot and the arrows.
    expected = list(range(round(DURATION / replay["config"].publish_period) + 1))
    body_path = next(p for p in robot_paths if p.endswith("/body"))
    assert sorted(tracks[body_path][".position"]) == expected
    assert sorted(tracks[arrows.arrow_path(5)][".position"]) == expected
    assert sorted(tracks[f"{arrows.arrow_path(5)}/arrow"][".scale"]) == expected


def test_recorded_arrows_equal_the_logged_strip_forces(replay):
    """At every recorded frame, each strip's arrow starts at the logged quarter-chord point, points along the
    logged force, and is |F|·force_scale long (the logs are sampled at the same instants)."""
    tracks = _tracks(replay["messages"])
    arrows = replay["visualizers"].force_arrows
    scale = replay["config"].force_scale
    times, forces = replay["logs"]["strip_force_W"]
    _, vortices = replay["logs"]["strip_bound_vortex_W"]
    period = replay["config"].publish_period
    checked = 0
    for frame in (2, 5, 10):
        j = int(np.argmin(np.abs(times - frame * period)))
        assert times[j] == pytest.approx(frame * period, abs=1e-12)
        ends = vortices[:, j].reshape(16, 2, 3)
        for strip in (0, 5, 8, 14):
            f_W = forces[3 * strip:3 * strip + 3, j]
            p_WQ = 0.5 * (ends[strip, 0] + ends[strip, 1])
            position = np.array(tracks[arrows.arrow_path(strip)][".position"][frame])
            x, y, z, w = tracks[arrows.arrow_path(strip)][".quaternion"][frame]
            length = tracks[f"{arrows.arrow_path(strip)}/arrow"][".scale"][frame][2]
            R_WA = RotationMatrix(Quaternion(w, x, y, z)).matrix()
            assert np.linalg.norm(f_W) > 1e-4  # a real force, not a degenerate case
            np.testing.assert_allclose(position, p_WQ, atol=1e-12)
            np.testing.assert_allclose(R_WA[:, 2], f_W / np.linalg.norm(f_W), atol=1e-9)
            assert length == pytest.approx(max(scale * np.linalg.norm(f_W), MIN_ARROW_LENGTH), rel=1e-9)
            checked += 1
    assert checked == 12


def test_unit_arrow_head_sits_at_the_tip_and_points_forward(replay):
    head = [m for m in replay["messages"] if isinstance(m, dict) and m.get("type") == "set_transform"
            and m["path"] == f"{replay['visualizers'].force_arrows.arrow_path(0)}/arrow/head"]
    matrix = np.array(head[-1]["matrix"]).reshape(4, 4).T  # column-major
    np.testing.assert_allclose(matrix[:3, 3], [0.0, 0.0, 1.0], atol=1e-15)  # the cone's apex at the unit tip
    np.testing.assert_allclose(matrix[:3, 2], [0.0, 0.0, -1.0], atol=1e-15)  # opening back along the shaft


def test_trail_is_drawn_as_a_line(replay):
    lines = [m for m in replay["messages"] if isinstance(m, dict) and m.get("type") == "set_object"
             and m["path"] == TRAIL_PATH]
    assert len(lines) == 1


def y_up(p_W) -> list[float]:
    """A point of Drake's z-up world W in the y-up world of three.js (the camera's coordinates)."""
    x, y, z = p_W
    return [x, z, -y]


def camera_placement(messages) -> tuple[np.ndarray, np.ndarray]:
    """(p_WC, p_WT): the camera's position and its target, in W, from the replay's last camera messages."""
    (target,) = [m["value"] for m in messages if isinstance(m, dict) and m.get("type") == "set_target"]
    position = [m["value"] for m in messages if isinstance(m, dict) and m.get("type") == "set_property"
                and m["path"] == "/Cameras/default/rotated/<object>" and m["property"] == "position"][-1]
    from_y_up = lambda v: np.array([v[0], -v[2], v[1]])  # noqa: E731
    return from_y_up(position), from_y_up(target)


def test_follow_camera_keeps_the_body_at_the_camera_target_in_every_frame(replay):
    """The camera looks at the body's first position; each frame moves the scene (robot, grid, axes) by
    p_WB(0) − p_WB(t), so that the recorded body is drawn at the camera's target all along."""
    tracks = _tracks(replay["messages"])
    times, p_WB = replay["logs"]["p_WB"]
    assert np.linalg.norm(p_WB[-1] - p_WB[0]) > 0.05  # the body moves (2 m/s for 50 ms)
    p_WC, p_WT = camera_placement(replay["messages"])
    np.testing.assert_allclose(p_WT, p_WB[0], atol=1e-12)
    np.testing.assert_allclose(p_WC - p_WT, VisualizationConfig().camera_offset, atol=1e-12)

    body_path = next(p for p in tracks if p.startswith("/drake/visualizer/") and p.endswith("/body"))
    body = tracks[body_path][".position"]
    expected_frames = list(range(round(DURATION / replay["config"].publish_period) + 1))
    for scene_path in FOLLOWED_SCENE_PATHS:
        offsets = tracks[scene_path][".position"]
        assert sorted(offsets) == expected_frames, scene_path
        for frame in expected_frames:
            # The scene's placement moves the recorded body (its pose in W) onto the camera's target.
            np.testing.assert_allclose(np.add(offsets[frame], body[frame]), p_WT, atol=1e-9)
            np.testing.assert_allclose(tracks[scene_path][".quaternion"][frame], [0.0, 0.0, 0.0, 1.0], atol=0)
    # Left after the animation as at its last frame (the robot stays at its last pose).
    (last,) = [m for m in replay["messages"] if isinstance(m, dict) and m.get("type") == "set_transform"
               and m["path"] == "/drake"]
    np.testing.assert_allclose(np.array(last["matrix"]).reshape(4, 4).T[:3, 3], tracks["/drake"][".position"][10])


def test_frame_path_camera_sees_the_whole_path_from_its_middle(tmp_path):
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    config = VisualizationConfig(camera="frame_path")
    meshcat.StartRecording(config.frames_per_second)
    # A tumbling fall: 17 m down while drifting 1 m forward.
    s = np.linspace(0.0, 1.0, 200)
    p_WB = np.column_stack([s, 0.1 * np.sin(20 * s), -17.0 * s**2])
    html = save_replay(meshcat, ReplayVisualizers(meshcat, None, None, config), tmp_path / "replay.html",
                       trail_W=p_WB).read_text()
    messages = _messages(html)
    p_WC, p_WT = camera_placement(messages)
    np.testing.assert_allclose(p_WT, 0.5 * (p_WB.min(axis=0) + p_WB.max(axis=0)), atol=1e-12)
    view = (p_WT - p_WC) / np.linalg.norm(p_WT - p_WC)
    np.testing.assert_allclose(-view, np.array(config.camera_offset) / np.linalg.norm(config.camera_offset),
                               atol=1e-12)
    half_fov = math.radians(Meshcat.PerspectiveCamera().fov) / 2
    to_points = (p_WB - p_WC) / np.linalg.norm(p_WB - p_WC, axis=1)[:, None]
    assert np.all(np.arccos(np.clip(to_points @ view, -1, 1)) < 0.95 * half_fov)  # every point in view
    assert not any(isinstance(m, dict) and m.get("type") == "set_transform" and m["path"] in FOLLOWED_SCENE_PATHS
                   for m in messages)  # the scene stays in world coordinates


def test_follow_camera_needs_the_trail_times(tmp_path):
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    meshcat.StartRecording()
    with pytest.raises(ValueError, match="trail_times"):
        save_replay(meshcat, None, tmp_path / "replay.html", trail_W=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="trail_times"):
        save_replay(meshcat, None, tmp_path / "replay.html", trail_W=np.zeros((3, 3)), trail_times=[0.0, 0.1, 0.1])
    assert not (tmp_path / "replay.html").exists()


def test_ports_are_named_and_sized():
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    arrows = ForceArrowVisualizer(meshcat, [f"s{k}" for k in range(3)])
    assert arrows.get_strip_force_input_port().get_name() == "strip_force_W"
    assert arrows.get_strip_force_input_port().size() == 9
    assert arrows.get_strip_bound_vortex_input_port().get_name() == "strip_bound_vortex_W"
    assert arrows.get_strip_bound_vortex_input_port().size() == 18
    with pytest.raises(ValueError, match="at least one strip"):
        ForceArrowVisualizer(meshcat, [])


def test_save_replay_refuses_when_recording_was_off(tmp_path):
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    builder = DiagramBuilder()
    aerobat = add_aerobat(builder)
    visualizers = add_visualization(builder, aerobat, None, meshcat, VisualizationConfig(record=False))
    assert visualizers.force_arrows is None
    with pytest.raises(ValueError, match="record = False"):
        save_replay(meshcat, visualizers, tmp_path / "replay.html")
    assert not (tmp_path / "replay.html").exists()
