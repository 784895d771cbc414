"""TUM trajectory files: round trip, yaw from quaternions, malformed lines."""

from __future__ import annotations

import numpy as np
import pytest

from slamcore.io import load_trajectory
from slamcore.io.tum import TumFormatError, read_tum, write_tum, yaw_to_quaternion


def test_write_then_read_gives_the_same_trajectory(tmp_path):
    rng = np.random.default_rng(0)
    trajectory = np.column_stack(
        (
            np.sort(rng.uniform(0, 100, 50)),
            rng.normal(size=(50, 2)) * 10,
            rng.uniform(-3.1, 3.1, 50),
        )
    )
    path = tmp_path / "t.tum"
    write_tum(path, trajectory, comments=["timestamp x y z qx qy qz qw"])
    assert path.read_text().startswith("# timestamp x y z qx qy qz qw\n")
    read = read_tum(path)
    assert read.dtype == np.float64 and read.shape == (50, 4)
    assert np.array_equal(read[:, :3], trajectory[:, :3])
    assert np.allclose(read[:, 3], trajectory[:, 3], atol=1e-12)


def test_yaw_is_read_from_a_general_quaternion(tmp_path):
    q = yaw_to_quaternion(np.array([2.5]))[0]
    (tmp_path / "q.txt").write_text(f"1.0 2 3 0.5 {q[0]} {q[1]} {q[2] * 2} {q[3] * 2}\n")
    read = read_tum(tmp_path / "q.txt")  # not normalised: yaw is still 2.5
    assert read[0].tolist() == pytest.approx([1.0, 2.0, 3.0, 2.5])


def test_heading_near_pi_survives_the_round_trip(tmp_path):
    trajectory = np.array([[0.0, 0, 0, np.pi - 1e-9], [1.0, 0, 0, -np.pi]])
    write_tum(tmp_path / "p.tum", trajectory)
    read = read_tum(tmp_path / "p.tum")
    assert np.allclose(np.cos(read[:, 3]), np.cos(trajectory[:, 3]))
    assert np.allclose(np.sin(read[:, 3]), np.sin(trajectory[:, 3]), atol=1e-9)


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("1 2 3", "expected 8 fields"),
        ("1 2 3 0 0 0 x 1", "not a number"),
        ("1 2 nan 0 0 0 0 1", "finite"),
        ("1 2 3 0 0 0 0 0", "zero length"),
    ],
)
def test_malformed_line_names_file_and_line(tmp_path, line, reason):
    path = tmp_path / "bad.tum"
    path.write_text("# comment\n" + line + "\n")
    with pytest.raises(TumFormatError, match=reason) as info:
        read_tum(path)
    assert str(info.value).startswith(f"{path}:2:")


def test_empty_file_gives_an_empty_trajectory(tmp_path):
    (tmp_path / "e.tum").write_text("# nothing\n")
    assert read_tum(tmp_path / "e.tum").shape == (0, 4)


def test_writer_rejects_wrong_shapes_and_non_finite_values(tmp_path):
    with pytest.raises(ValueError, match="shape"):
        write_tum(tmp_path / "x.tum", np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        write_tum(tmp_path / "x.tum", np.array([[0.0, np.nan, 0, 0]]))


def test_load_trajectory_tells_tum_from_carmen(tmp_path):
    write_tum(tmp_path / "a.txt", np.array([[1.0, 2.0, 3.0, 0.5]]))
    log = tmp_path / "a.log"
    log.write_text("# c\nFLASER 3 1 1 1 5 6 0.1 7 8 0.2 1.0 h 1.0\n")
    assert load_trajectory(tmp_path / "a.txt")[0].tolist() == pytest.approx([1.0, 2.0, 3.0, 0.5])
    assert load_trajectory(log).tolist() == [[1.0, 5.0, 6.0, 0.1]]
    assert load_trajectory(log, "odom").tolist() == [[1.0, 7.0, 8.0, 0.2]]
    with pytest.raises(FileNotFoundError):
        load_trajectory(tmp_path / "missing.tum")
