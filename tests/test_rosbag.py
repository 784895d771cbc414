"""ROS bags in and out (rosbags): the simulator's drive as CARMEN and as bags, replayed alike."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from typer.testing import CliRunner

from slamcore.cli import app
from slamcore.engine import EngineConfig, build_engine
from slamcore.engine.replay import laser_spec_from_log, log_records, replay_log
from slamcore.io.carmen import CarmenWriter
from slamcore.io.rosbag import BagFormatError, BagReader, BagTopics, is_bag
from slamcore.io.rosbag_writer import BagWriter
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from slamcore.types import ImuSample, LaserScan, Odometry, Pose2D
from tests.server_fixtures import FAST_CONFIG, running_server

runner = CliRunner()
DRIVE_S = 20.0
PARTICLES = 5


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A 20-s simulated drive written as a CARMEN log and, in the same pass, as an mcap bag."""
    out = tmp_path_factory.mktemp("drive")
    sim = Simulator(make_world("hospital"), lidar=LIDAR_PRESETS["tim781"], seed=3)
    paths = sim.write(out, duration_s=DRIVE_S, name="ward", bag=out / "ward.mcap")
    return sim, paths


def _trajectory(path) -> np.ndarray:
    config = EngineConfig().with_overrides({"filter": {"particles": PARTICLES}})
    engine = build_engine(config, laser_spec_from_log(path), seed=0)
    stats = replay_log(engine, path)
    assert stats.scans > 0
    return engine.trajectory()


def _same_message(a, b) -> None:
    assert type(a) is type(b)
    assert a.timestamp == pytest.approx(b.timestamp, abs=1e-6)
    if isinstance(a, LaserScan):
        np.testing.assert_array_equal(a.ranges, b.ranges)  # float32 both ways: exact
        assert a.angle_min == pytest.approx(b.angle_min, abs=1e-6)  # the message holds float32
        assert a.angle_increment == pytest.approx(b.angle_increment, abs=1e-7)
        assert (a.range_min, a.range_max) == pytest.approx((b.range_min, b.range_max), abs=1e-6)
    elif isinstance(a, Odometry):
        assert (a.x, a.y, a.v, a.omega) == (b.x, b.y, b.v, b.omega)
        assert math.remainder(a.theta - b.theta, math.tau) == pytest.approx(0.0, abs=1e-12)
    else:
        assert (a.gyro_z, a.accel_x, a.accel_y, a.yaw) == (b.gyro_z, b.accel_x, b.accel_y, b.yaw)


def test_the_sim_bag_holds_the_drive_message_for_message(drive):
    sim, paths = drive
    reader = BagReader(paths["bag"])
    events = list(sim.stream(DRIVE_S))
    records = list(reader)
    assert [kind for kind, _ in records] == [event.kind for event in events]
    for (_, message), event in zip(records, events, strict=True):
        _same_message(message, event.message)
    for topic in ("/ground_truth", "/map", "/tf", "/tf_static"):
        assert topic in reader.topics
    assert reader.laser_spec().mount == sim.laser_spec.mount
    assert reader.frames() == {"laser": "base_link", "base_link": "odom", "odom": "map"}


def test_replaying_a_carmen_log_and_its_bag_gives_the_same_trajectory(drive, tmp_path):
    _, paths = drive
    bag = tmp_path / "replayed.mcap"
    result = runner.invoke(
        app,
        ["replay", str(paths["log"]), "--particles", str(PARTICLES), "--bag-out", str(bag),
         "--out-traj", str(tmp_path / "carmen.tum")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    carmen = np.loadtxt(tmp_path / "carmen.tum")
    # The bag holds what the CARMEN replay fed, the poses it estimated and its final map.
    fed = list(log_records(paths["log"]))
    copied = list(log_records(bag))
    assert len(copied) == len(fed)
    for (kind_a, a), (kind_b, b) in zip(fed, copied, strict=True):
        assert kind_a == kind_b
        _same_message(a, b)
    with AnyReader([bag]) as reader:
        poses = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages([c for c in reader.connections if c.topic == "/pose"])
        ]
        grids = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages([c for c in reader.connections if c.topic == "/map"])
        ]
    assert len(poses) == carmen.shape[0]
    stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in poses]
    np.testing.assert_allclose(stamps, carmen[:, 0], rtol=0, atol=1e-6)
    # The online estimates: the best particle's final trajectory revises them by centimetres.
    online = np.array([(p.pose.position.x, p.pose.position.y) for p in poses])
    assert np.hypot(*(online - carmen[:, 1:3]).T).max() < 0.3
    assert len(grids) == 1 and grids[0].info.width * grids[0].info.height == grids[0].data.size
    assert np.count_nonzero(grids[0].data > 65) > 100  # walls were mapped

    from_bag = _trajectory(bag)
    # Bag replay feeds the engine exactly what the bag holds: a CARMEN log of the same
    # messages replays to the same trajectory, bit for bit.
    twin = tmp_path / "twin.clf"
    with CarmenWriter(twin) as writer:
        writer.write_param("robot_frontlaser_offset", repr(laser_spec_from_log(bag).mount.x))
        odom = Pose2D()
        for kind, message in copied:
            if kind == "odom":
                odom = message.pose
            elif kind == "imu":
                writer.write_imu(message)
            else:
                writer.write_laser(message, odom, odom, sensor="ROBOTLASER1")
    np.testing.assert_array_equal(_trajectory(twin), from_bag)
    # Against the original log the only inputs that differ are the LaserScan angles (float32 in
    # the message) and quaternion round-off of headings (1e-16 rad): numeric noise, which the
    # filter's resampling turns into centimetres (3.6 cm at most, 3 mm on average here).
    assert from_bag.shape == carmen[:, :4].shape
    np.testing.assert_array_equal(from_bag[:, 0], carmen[:, 0])
    gap = np.hypot(*(from_bag[:, 1:3] - carmen[:, 1:3]).T)
    assert gap.max() < 0.15, gap.max()


def _ros1_bag(path, scan_frame: str, tf_edges: list[tuple[str, str, tuple, tuple]]):
    """A ROS 1 bag written with rosbags' own writer: 3 scans, 3 odometry, static tf edges
    ``(parent, child, (x, y, z), (qx, qy, qz, qw))``."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    types = store.types
    time_type, header_type = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]

    def header(t: float, frame: str):
        stamp = time_type(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        return header_type(seq=0, stamp=stamp, frame_id=frame)

    vector, quaternion = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Quaternion"]
    with Ros1Writer(path) as writer:
        tf = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=store)
        scan = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=store)
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        transforms = [
            types["geometry_msgs/msg/TransformStamped"](
                header=header(100.0, parent),
                child_frame_id=child,
                transform=types["geometry_msgs/msg/Transform"](
                    translation=vector(x=xyz[0], y=xyz[1], z=xyz[2]),
                    rotation=quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
            for parent, child, xyz, q in tf_edges
        ]
        message = types["tf2_msgs/msg/TFMessage"](transforms=transforms)
        writer.write(tf, 100 * 10**9, store.serialize_ros1(message, "tf2_msgs/msg/TFMessage"))
        for k in range(3):
            t = 100.0 + 0.1 * k
            pose = types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=0.1 * k, y=0.0, z=0.0),
                orientation=quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            )
            twist = types["geometry_msgs/msg/Twist"](
                linear=vector(x=1.0, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0)
            )
            odometry = types["nav_msgs/msg/Odometry"](
                header=header(t, "odom"),
                child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](
                    pose=pose, covariance=np.zeros(36)
                ),
                twist=types["geometry_msgs/msg/TwistWithCovariance"](
                    twist=twist, covariance=np.zeros(36)
                ),
            )
            writer.write(
                odom, int(t * 1e9), store.serialize_ros1(odometry, "nav_msgs/msg/Odometry")
            )
            laser = types["sensor_msgs/msg/LaserScan"](
                header=header(t + 0.01, scan_frame),
                angle_min=-1.0,
                angle_max=1.0,
                angle_increment=0.5,
                time_increment=0.0,
                scan_time=0.1,
                range_min=0.1,
                range_max=10.0,
                ranges=np.array([1.0, 2.0, 3.0, 4.0, math.inf], dtype=np.float32),
                intensities=np.zeros(0, dtype=np.float32),
            )
            writer.write(
                scan,
                int((t + 0.01) * 1e9),
                store.serialize_ros1(laser, "sensor_msgs/msg/LaserScan"),
            )


def test_reads_a_ros1_bag_that_rosbags_wrote_with_an_upside_down_laser(tmp_path):
    bag = tmp_path / "robot.bag"
    upside_down = (1.0, 0.0, 0.0, 0.0)  # 180 deg about x: the laser hangs under a plate
    _ros1_bag(
        bag,
        "/laser",  # ROS 1 frames may carry a leading slash
        [
            ("base_link", "plate", (0.3, 0.1, 0.2), (0.0, 0.0, math.sin(0.25), math.cos(0.25))),
            ("plate", "laser", (0.0, 0.0, -0.05), upside_down),
        ],
    )
    assert is_bag(bag)
    spec = laser_spec_from_log(bag)
    assert (spec.mount.x, spec.mount.y, spec.mount.theta) == pytest.approx((0.3, 0.1, 0.5))
    records = list(log_records(bag))
    assert [kind for kind, _ in records] == ["odom", "scan"] * 3
    odom, scan = records[2][1], records[3][1]
    assert (odom.timestamp, odom.x, odom.v) == pytest.approx((100.1, 0.1, 1.0))
    assert scan.timestamp == pytest.approx(100.11)
    # Upside down, beam angle a points at -a: the upright twin sweeps the other way.
    assert (scan.angle_min, scan.angle_increment) == pytest.approx((-1.0, 0.5))
    np.testing.assert_array_equal(scan.ranges, np.array([math.inf, 4, 3, 2, 1], np.float32))
    assert scan.valid_mask().tolist() == [False, True, True, True, True]


def test_a_bag_without_the_scan_topic_is_an_error_that_lists_its_topics(drive):
    _, paths = drive
    with pytest.raises(BagFormatError) as error:
        BagReader(paths["bag"], BagTopics(scan="/front_scan"))
    message = str(error.value)
    assert "no sensor_msgs/msg/LaserScan on '/front_scan'" in message
    assert "/scan (sensor_msgs/msg/LaserScan, 301)" in message
    assert "/odom (nav_msgs/msg/Odometry" in message
    result = runner.invoke(app, ["replay", str(paths["bag"]), "--scan-topic", "/front_scan"])
    assert result.exit_code == 1
    assert "/odom (nav_msgs/msg/Odometry" in result.output


def test_an_unknown_frame_is_an_error_that_lists_the_bags_frames(drive, tmp_path):
    _, paths = drive
    with pytest.raises(BagFormatError) as error:
        laser_spec_from_log(paths["bag"], topics=BagTopics(base_frame="base_footprint"))
    message = str(error.value)
    assert "frame 'base_footprint' is not in the tf tree" in message
    assert "base_link, laser, map, odom" in message
    lone = tmp_path / "lone.bag"
    _ros1_bag(lone, "front_laser", [])
    with pytest.raises(BagFormatError, match="frames: none"):
        laser_spec_from_log(lone)
    result = runner.invoke(app, ["info", str(paths["bag"]), "--base-frame", "chassis"])
    assert result.exit_code == 1 and "'chassis' is not in the tf tree" in result.output


@pytest.mark.parametrize("name", ["copy.db3", "copy.bag", "copy_folder"])
def test_every_bag_kind_reads_back_what_was_written(tmp_path, name):
    scans = [
        LaserScan.create(10.0 + 0.1 * k, [1.0, math.nan, 2.5], -0.5, 0.5, 0.0, 8.0)
        for k in range(3)
    ]
    odometry = [Odometry.create(10.0 + 0.1 * k, 0.1 * k, 0.0, 0.2 * k) for k in range(3)]
    imu = [ImuSample.create(10.0 + 0.1 * k, 0.01 * k, yaw=0.1 * k) for k in range(3)]
    messages = [m for triple in zip(odometry, imu, scans, strict=True) for m in triple]
    path = tmp_path / name
    with BagWriter(path, laser_frame="lidar") as writer:
        writer.write_laser_mount(Pose2D(0.1, -0.2, math.pi / 2), 10.0)
        for message in messages:
            writer.write_message(message)
    assert is_bag(path) and not any(p.name.startswith(".bag-") for p in tmp_path.iterdir())
    read = [message for _, message in log_records(path)]
    assert len(read) == len(messages)
    for a, b in zip(read, messages, strict=True):
        _same_message(a, b)
    mount = laser_spec_from_log(path).mount
    assert (mount.x, mount.y, mount.theta) == pytest.approx((0.1, -0.2, math.pi / 2))
    with pytest.raises(FileExistsError):
        BagWriter(path)


def test_a_replay_job_runs_a_bag_from_the_logs_folder(drive, tmp_path):
    _, paths = drive
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "ward.mcap").write_bytes(paths["bag"].read_bytes())
    with running_server(tmp_path / "data", logs_dir=logs) as server, server.client() as client:
        listed = client.get("/api/v1/logs").json()["logs"]
        assert [entry["name"] for entry in listed] == ["ward.mcap"]
        body = {"log": "ward.mcap", "config": FAST_CONFIG, "max_scans": 40}
        job = client.post("/api/v1/jobs", json=body)
        assert job.status_code == 201, job.text
        final = _wait_finished(client, job.json()["id"])
    assert final["status"] == "done", final
    assert final["scans_done"] == 40


def test_an_uploaded_bag_is_replayed_and_a_bag_without_scans_is_refused(drive, tmp_path):
    _, paths = drive
    options = json.dumps({"config": FAST_CONFIG, "max_scans": 30, "speed": "max"})
    with running_server(tmp_path / "data") as server, server.client() as client:
        files = {"file": ("ward.mcap", paths["bag"].read_bytes(), "application/octet-stream")}
        job = client.post("/api/v1/jobs/upload", files=files, data={"options": options})
        assert job.status_code == 201, job.text
        final = _wait_finished(client, job.json()["id"])
        assert final["status"] == "done" and final["scans_done"] == 30, final
        junk = {"file": ("empty.mcap", b"not a bag at all", "application/octet-stream")}
        refused = client.post("/api/v1/jobs/upload", files=junk, data={"options": options})
        assert refused.status_code == 422, refused.text
        assert refused.json()["field"] == "file" and "ROS bag" in refused.text


def _wait_finished(client, job_id: str, timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "cancelled", "interrupted"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job did not finish: {job}")


def test_the_server_and_the_cli_load_rosbags_only_for_a_bag():
    # rosbags costs about 8 MB of resident memory; CARMEN replays and the server go without it
    code = (
        "import sys, server.app, slamcore.cli, slamcore.engine.replay, slamcore.sim; "
        "print(any(m.startswith('rosbags') for m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False", done.stdout + done.stderr
