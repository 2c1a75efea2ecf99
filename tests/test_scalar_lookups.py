"""Scalar fast paths give exactly what their array versions give (the lockstep loop uses them per tick)."""
import math

import can
import numpy as np

from hil_runtime.preview.friction import FrictionMap, FrictionPatch
from hil_runtime.canio.virtual import LockstepVirtualBus
from hil_runtime.track.path import Path, Segment
from sim_ecu.plant.vehicle_plant import PlantTruth
from hil_runtime.config.sensors import SensorConfig, SensorNoise
from sim_ecu.sensors import SENSOR_INPUTS, Sensors


def test_mu_at1_equals_mu_at_with_patches_and_nan():
    fm = FrictionMap([(0.0, 1.0), (50.0, 0.3), (80.0, 0.7)])
    fm.apply_patch(FrictionPatch(1, 40.0, 20.0, 0.5))
    fm.apply_patch(FrictionPatch(2, 55.0, 5.0, 0.2))
    s = np.concatenate((np.linspace(-10.0, 120.0, 1301), [40.0, 60.0, 80.0, math.nan, math.inf]))
    assert [fm.mu_at1(float(x)) for x in s] == fm.mu_at(s).tolist()


def test_path_project_scalar_matches_pose_at():
    path = Path.from_segments([Segment.straight(20.0), Segment.arc(15.0, math.pi), Segment.straight(10.0)])
    p = path.project(25.0, 8.0, s_hint=24.0, yaw_rad=1.0)
    x, y, h = path.pose_at(p.s_m)
    assert math.isclose(-(25.0 - x) * math.sin(h) + (8.0 - y) * math.cos(h), p.lateral_offset_m, abs_tol=1e-12)
    assert -math.pi <= p.heading_error_rad < math.pi


def _truth():
    z4 = (0.0, 0.0, 0.0, 0.0)
    return PlantTruth(1.0, 10.0, 2.0, 0.3, 12.0, 0.2, 12.01, 0.016, 0.1, 1.5, 0.8, 10.0, (40.0, 41.0, 39.0, 39.5),
                      z4, z4, z4, z4, z4, z4, z4, 100.0, 3000.0, 100.0, 0.0, (50.0, 50.0), np.zeros((4, 2)))


def test_sensor_reader_draws_like_value():
    noise = SensorNoise(0.01, 0.02, 0.02, 0.005, 0.02, 0.02, 0.02, 0.1)
    cfg = SensorConfig(seed=3, noise=noise, bias=SensorNoise(accel_mps2=0.1))
    a, b = Sensors(cfg), Sensors(cfg)
    tr = _truth()
    names = sorted(SENSOR_INPUTS)
    readers = [b.reader(n) for n in names]
    for _ in range(3):
        assert [a.value(n, tr) for n in names] == [r(tr) for r in readers]
    rng = np.random.default_rng(3)
    assert Sensors(cfg).value("wheel_speed_fr", tr) == 41.0 + (0.0 + float(rng.normal(0.0, 0.01)))


def test_lockstep_virtual_bus_delivers_a_copy():
    with LockstepVirtualBus(channel="test-lockstep-bus") as tx, LockstepVirtualBus(channel="test-lockstep-bus") as rx:
        msg = can.Message(arbitration_id=0x123, data=[1, 2, 3], is_extended_id=False, timestamp=5.0)
        tx.send(msg)
        got = rx.recv(0.0)
        assert got is not msg and got.data == msg.data and got.data is not msg.data
        assert got.arbitration_id == 0x123 and got.is_rx and got.channel == "test-lockstep-bus"
        assert tx.recv(0.0) is None
