"""Pose-log interpolation: exact (linear + slerp) and the SDK's legacy behaviour, against hand-computed poses."""

from pathlib import Path

import numpy as np
import pytest

from nightbench.errors import NightbenchError
from nightbench.geometry.poses import PoseLog, path_length
from nightbench.geometry.transforms import inv_se3, se3_from_xyzrpy


def make_log():
    t = np.array([0, 100, 200, 300], dtype=np.int64)
    xyzrpy = np.array([[0, 0, 0, 0, 0, 0], [10, 0, 0, 0, 0, 0.4], [20, 2, 0, 0, 0, 0.8], [30, 2, 0, 0, 0, 0.8]],
                      dtype=np.float64)
    return PoseLog(Path("gps/ins.csv"), t, se3_from_xyzrpy(xyzrpy))


def test_exact_interpolation_hand_computed():
    log = make_log()
    T = log.interpolate([25, 150, 300])
    np.testing.assert_allclose(T[0], se3_from_xyzrpy([2.5, 0, 0, 0, 0, 0.1]), atol=1e-12)
    np.testing.assert_allclose(T[1], se3_from_xyzrpy([15, 1, 0, 0, 0, 0.6]), atol=1e-12)
    np.testing.assert_allclose(T[2], log.T_world_vehicle[3], atol=1e-12)


def test_sdk_legacy_snaps_to_earlier_sample():
    log = make_log()
    T = log.interpolate([25, 99, 100, 299], mode="sdk-legacy")
    for k, i in enumerate([0, 0, 1, 2]):
        np.testing.assert_allclose(T[k], log.T_world_vehicle[i])


def test_scan_poses_legacy_shift_and_drop():
    log = make_log()
    scans = np.array([50, 120, 250])
    T_exact, kept = log.scan_poses(scans, "exact")
    assert kept.tolist() == [0, 1, 2]
    np.testing.assert_allclose(T_exact[1], log.interpolate([120])[0])
    T_legacy, kept = log.scan_poses(scans, "sdk-legacy")
    assert kept.tolist() == [0, 1]  # last scan dropped
    np.testing.assert_allclose(T_legacy[0], log.T_world_vehicle[1])  # scan 0 gets scan 1's snapped pose (t=100)
    np.testing.assert_allclose(T_legacy[1], log.T_world_vehicle[2])  # scan 1 gets scan 2's (t=200)


@pytest.mark.parametrize("mode", ["exact", "sdk-legacy"])
def test_outside_the_log_is_an_error(mode):
    log = make_log()
    with pytest.raises(NightbenchError, match=r"does not cover 1 .* first 301") as e:
        log.interpolate([10, 301], mode=mode)
    assert "ins.csv" in str(e.value)
    with pytest.raises(NightbenchError, match="first -1"):
        log.interpolate([-1], mode=mode)


def test_from_ins_moves_into_vehicle_frame():
    class Ins:
        path = Path("ins.csv")
        timestamps = np.array([0, 10])
        T_world_ins = se3_from_xyzrpy(np.array([[5, 1, 0, 0, 0, 0.3], [6, 1, 0, 0, 0, 0.3]]))

    T_vehicle_ins = se3_from_xyzrpy([-0.5, 0.1, -1.0, 0.01, 0.02, 0.5])
    log = PoseLog.from_ins(Ins, T_vehicle_ins)
    # A point fixed on the vehicle seen through both chains lands at the same world position.
    p_ins = np.array([1.0, 2.0, 3.0, 1.0])
    p_vehicle = T_vehicle_ins @ p_ins
    np.testing.assert_allclose(log.T_world_vehicle[0] @ p_vehicle, Ins.T_world_ins[0] @ p_ins)
    np.testing.assert_allclose(log.T_world_vehicle[0], Ins.T_world_ins[0] @ inv_se3(T_vehicle_ins))


def test_path_length():
    log = make_log()
    np.testing.assert_allclose(path_length(log.T_world_vehicle), [0, 10, 10 + np.hypot(10, 2),
                                                                  20 + np.hypot(10, 2)])
