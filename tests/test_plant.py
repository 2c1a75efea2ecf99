"""Behaviour tests of the simulated vehicle plant (sim_ecu.plant) against physics."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.track.path import Segment
from sim_ecu.plant.vehicle_plant import PlantStart, VehiclePlant

ROOT = Path(__file__).resolve().parents[1]
G = 9.81


@pytest.fixture(scope="module")
def tell():
    return load_vehicle(ROOT / "configs/vehicles/tell_ev.yaml")


@pytest.fixture(scope="module")
def twizy():
    return load_vehicle(ROOT / "configs/vehicles/zebra_twizy.yaml")


def run(plant, seconds, torque=0.0, brake=0.0, steer=0.0, tick=0.01):
    """Advance in ticks, return the list of truths after each tick."""
    out = []
    for _ in range(round(seconds / tick)):
        plant.advance(tick, torque, brake, steer)
        out.append(plant.truth)
    return out


@pytest.mark.parametrize("name", ["tell", "twizy"])
def test_coast_down_matches_resistance_model(name, request):
    p = request.getfixturevalue(name)
    v0, T = 25.0 if name == "twizy" else 30.0, 15.0
    plant = VehiclePlant(p, start=PlantStart(speed_mps=v0), pure_delay_s=0.0)
    run(plant, T)
    v_sim = plant.truth.vx_mps
    # reference: m_eff dv/dt = -(f_R m g + 0.5 rho cd A v^2), m_eff incl. wheels, carrier and motor
    m, R = p.chassis.mass_kg, p.wheel.radius_m
    j_carrier = p.motor.inertia_kgm2 * p.driveline.gear_ratio**2 + p.driveline.differential_inertia_kgm2
    m_eff = m + (4 * p.wheel.inertia_kgm2 + j_carrier) / R**2
    k_aero = 0.5 * p.aero.air_density_kg_per_m3 * p.aero.drag_coefficient * p.aero.frontal_area_m2
    f = lambda v: -(p.wheel.rolling_resistance_coeff * m * G + k_aero * v * v) / m_eff
    v, h = v0, 1e-3
    for _ in range(round(T / h)):
        k1 = f(v); k2 = f(v + h / 2 * k1); k3 = f(v + h / 2 * k2); k4 = f(v + h * k3)
        v += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    lost = v0 - v
    assert lost > 3.0  # the resistances did something
    assert abs(v_sim - v) < 0.001 * lost, (v_sim, v)  # without the rotating inertias: > 4 % of lost
    assert abs(plant.truth.distance_m - plant.truth.x_m) < 1e-6


def _circle_fit(x, y):
    a = np.column_stack((x, y, np.ones_like(x)))
    b = -(x * x + y * y)
    c = np.linalg.lstsq(a, b, rcond=None)[0]
    xc, yc = -c[0] / 2, -c[1] / 2
    return math.sqrt(xc * xc + yc * yc - c[2])


@pytest.mark.parametrize("name,v_ref,steer", [("tell", 15.0, 0.04), ("twizy", 10.0, 0.08)])
def test_steady_state_circle(name, v_ref, steer, request):
    p = request.getfixturevalue(name)
    plant = VehiclePlant(p, start=PlantStart(speed_mps=v_ref), pure_delay_s=0.0)
    i_g, R = p.driveline.gear_ratio, p.wheel.radius_m
    xs, ys, tr = [], [], None
    integ = 0.0
    for k in range(800):  # 8 s: speed PI on the motor torque
        tr = plant.truth
        e = v_ref - tr.speed_mps
        integ += e * 0.01
        tq = (2000.0 * e + 800.0 * integ) * R / i_g + 20.0
        plant.advance(0.01, tq, 0.0, steer)
        if k >= 500:
            xs.append(plant.truth.x_m)
            ys.append(plant.truth.y_m)
    tr = plant.truth
    r_fit = _circle_fit(np.array(xs), np.array(ys))
    v = tr.speed_mps
    assert abs(v - v_ref) < 0.05
    assert 1.0 < tr.ay_mps2 < 8.0  # a real, left-hand (positive) circle
    centripetal = v * v / r_fit
    assert tr.ay_mps2 == pytest.approx(centripetal * math.cos(tr.sideslip_rad), rel=0.002)
    assert tr.ay_mps2 == pytest.approx(v * tr.yaw_rate_rad_s, rel=0.002)
    # outer (right) wheels carry more load in a left turn
    assert tr.wheel_load_N[1] > tr.wheel_load_N[0] and tr.wheel_load_N[3] > tr.wheel_load_N[2]


def test_open_differential_split_mu(tell):
    p = tell
    split = lambda xy: np.where(xy[:, 1] > 0.0, 0.1, 1.0)  # left wheels on mu 0.1
    plant = VehiclePlant(p, start=PlantStart(speed_mps=1.4), pure_delay_s=0.0, friction=split)
    hist = run(plant, 1.5, torque=p.motor.max_torque_Nm)
    late = hist[50:]
    tl = np.array([h.halfshaft_torque_Nm[0] for h in late])
    trq = np.array([h.halfshaft_torque_Nm[1] for h in late])
    assert abs(tl.mean() - trq.mean()) < 0.01 * abs(trq.mean()) + 1.0
    assert hist[-1].mu == (0.1, 1.0, 0.1, 1.0)
    # the side torque is limited by the low-mu wheel, far below half the motor torque at the wheels
    assert trq.mean() < 0.5 * p.motor.max_torque_Nm * p.driveline.gear_ratio * 0.5
    end = hist[-1]
    R = p.wheel.radius_m
    assert end.wheel_speed_rad_s[0] * R > 5.0 * end.vx_mps  # low-mu wheel spins up
    assert end.slip_ratio[0] > 0.6
    assert 0.0 <= end.slip_ratio[1] < 0.05               # high-mu wheel does not
    assert end.motor_speed_rpm <= p.motor.max_speed_rpm * 1.001


@pytest.mark.parametrize("delay_ms", [0, 50, 100])
def test_pure_delay_is_exact(tell, delay_ms):
    p = tell
    plant = VehiclePlant(p, pure_delay_s=delay_ms / 1000.0)
    assert plant.delay_steps == delay_ms
    run(plant, 0.3, torque=0.0, brake=100.0, tick=0.001)  # t0 = 0.3 s, car held on the brakes
    t0, req, T = plant.t_s, 150.0, p.motor.time_constant_s
    hist = run(plant, 0.3, torque=req, brake=100.0, tick=0.001)
    tau = np.array([h.motor_torque_Nm for h in hist])
    t = np.array([h.t_s for h in hist]) - t0
    nd = delay_ms
    assert np.all(tau[:nd] == 0.0)             # nothing up to and including t0 + delay
    assert tau[nd] > 0.0                        # first step after t0 + delay responds
    assert all(h.motor_torque_request_applied_Nm == 0.0 for h in hist[:nd])
    ts = t[nd:] - nd * 1e-3
    expect = req * (1.0 - np.exp(-ts / T))
    assert np.max(np.abs(tau[nd:] - expect)) < 0.01 * req
    assert hist[-1].speed_mps == 0.0            # and the brakes held the car


def test_pure_delay_exact_across_10ms_ticks(tell):
    plant = VehiclePlant(tell, pure_delay_s=0.055)
    run(plant, 0.3, brake=100.0)
    req, T = 150.0, tell.motor.time_constant_s
    hist = run(plant, 0.2, torque=req, brake=100.0)  # 10 ms ticks, delay = 5.5 ticks
    tau = [h.motor_torque_Nm for h in hist]
    assert tau[:5] == [0.0] * 5                  # up to t0 + 50 ms
    assert tau[5] == pytest.approx(req * (1 - math.exp(-0.005 / T)), rel=2e-3)   # t0 + 60 ms
    assert tau[9] == pytest.approx(req * (1 - math.exp(-0.045 / T)), rel=2e-3)   # t0 + 100 ms


def test_full_throttle_launch_low_mu(tell):
    p = tell
    plant = VehiclePlant(p, start=PlantStart(speed_mps=5 / 3.6), pure_delay_s=0.0, friction=lambda xy: np.full(4, 0.3))
    hist = run(plant, 3.0, torque=p.motor.max_torque_Nm)
    R = p.wheel.radius_m
    w_front = np.array([h.wheel_speed_rad_s[:2] for h in hist])
    assert np.all(np.isfinite(w_front))
    rpm = np.array([h.motor_speed_rpm for h in hist])
    assert rpm.max() <= p.motor.max_speed_rpm * 1.001
    assert w_front.max() * R < 1.05 * p.motor.max_speed_rpm * math.pi / 30 / p.driveline.gear_ratio * R
    assert w_front.max() * R < p.max_speed_mps * 1.01
    assert w_front.max() * R > 20.0                       # they did spin up
    assert max(h.slip_ratio[0] for h in hist) > 0.6
    # power limit respected at the motor
    w_m = rpm * math.pi / 30
    tau = np.array([h.motor_torque_Nm for h in hist])
    assert np.all(tau * w_m <= p.motor.max_power_W * 1.001)
    # the car still accelerates on 0.3 (front axle ~ 0.6 m g share)
    assert 3.0 < hist[-1].vx_mps < 1.4 + 3.0 * 0.3 * G
    # rear wheels roll freely
    assert abs(hist[-1].slip_ratio[2]) < 0.02


@pytest.mark.slow
def test_standstill_is_stable(tell, twizy):
    for p in (tell, twizy):
        plant = VehiclePlant(p)
        run(plant, 10.0)
        t = plant.truth
        assert (t.x_m, t.y_m, t.speed_mps, t.yaw_rate_rad_s) == (0.0, 0.0, 0.0, 0.0)
        assert all(w == 0.0 for w in t.wheel_speed_rad_s)
        # brakes applied, and motor torque the brakes can hold: no creep
        plant = VehiclePlant(p)
        run(plant, 10.0, torque=0.3 * p.motor.max_torque_Nm, brake=80.0)
        t = plant.truth
        assert abs(t.x_m) < 1e-3 and t.speed_mps < 1e-6
        assert all(w == 0.0 for w in t.wheel_speed_rad_s)
        assert t.motor_torque_Nm == pytest.approx(0.3 * p.motor.max_torque_Nm, rel=1e-6)


def test_braking_100bar_about_1g_and_stops_without_reversing(tell, twizy):
    for p in (tell, twizy):
        plant = VehiclePlant(p, start=PlantStart(speed_mps=20.0))
        hist = run(plant, 6.0, brake=100.0)
        v = np.array([h.vx_mps for h in hist])
        i0, i1 = 30, np.argmax(v < 5.0)  # after the brake lag, until 5 m/s
        decel = (v[i0] - v[i1]) / ((i1 - i0) * 0.01)
        assert 0.85 * G < decel < 1.15 * G, decel
        end = hist[-1]
        assert end.speed_mps < 1e-3
        assert all(w == 0.0 for w in end.wheel_speed_rad_s)  # held exactly by the brakes
        # after the stop only the tyre spring-back moves the car, by centimetres, not a roll-back
        x = np.array([h.x_m for h in hist])
        assert x.max() - end.x_m < 0.05
        assert min(min(h.wheel_speed_rad_s) for h in hist) * p.wheel.radius_m > -0.3


def test_150kmh_stable_and_smooth(tell):
    plant = VehiclePlant(tell, start=PlantStart(speed_mps=150 / 3.6))
    hist = run(plant, 2.0)
    hist += run(plant, 3.0, steer=0.01)
    vx = np.array([h.vx_mps for h in hist])
    r = np.array([h.yaw_rate_rad_s for h in hist])
    ay = np.array([h.ay_mps2 for h in hist])
    assert np.all(np.isfinite(vx)) and np.all(np.isfinite(r))
    assert np.all(np.abs(np.diff(vx)) < 0.02)           # smooth coast-down, no chatter
    assert np.max(np.abs(np.diff(ay[210:]))) < 0.2      # no oscillation once steered
    assert 2.0 < ay[-1] < 8.0 and r[-1] > 0             # a sensible high-speed response
    assert abs(ay[-1] - vx[-1] * r[-1]) < 0.05 * ay[-1]


def test_deterministic_and_compiled_equals_vm(tell):
    def go(compile):
        pl = VehiclePlant(tell, start=PlantStart(speed_mps=3.0), compile=compile,
                          friction=lambda xy: np.where(xy[:, 0] > 5.0, 0.3, 1.0))
        run(pl, 1.0, torque=200.0, steer=0.05)
        run(pl, 0.5, brake=60.0, steer=0.05)
        return pl.state
    a = go(None)
    assert np.array_equal(a, go(None))
    b = go(False)
    assert np.array_equal(b, go(False))
    assert np.allclose(a, b, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("segments", [[Segment.straight(60.0)],
                                      [Segment.straight(10.0), Segment.arc(radius_m=8.0, angle_rad=math.pi),
                                       Segment.clothoid(10.0, 0.125, 0.0), Segment.straight(20.0)]],
                         ids=["straight", "u_turn_with_clothoid"])
def test_wheel_friction_projects_only_near_an_edge_and_gives_the_projected_mu(segments):
    """The simulator's per-wheel mu equals projecting every wheel at every call (exactly), over wheels
    driving along the path with lateral offsets up to 2.5 m, a 0.5 m patch and a removed patch; and it
    projects far less often."""
    from hil_runtime.preview.friction import FrictionMap, FrictionPatch
    from hil_runtime.track.path import Path as TrackPath
    from sim_ecu.node import WheelFriction
    path = TrackPath.from_segments(segments)
    fmap = FrictionMap([(0.0, 1.0), (11.3, 0.3), (14.0, 0.8), (30.0, 0.5)])
    calls = []
    project = path.project

    class CountingPath:               # the real path's projections, counted
        curvature_1pm = path.curvature_1pm

        def project(self, *a, **kw):
            calls.append(1)
            return project(*a, **kw)
    wf = WheelFriction(fmap, CountingPath())
    rng = np.random.default_rng(3)
    offsets = np.array([[1.1, 0.8], [1.1, -0.8], [-1.5, 0.8], [-1.5, -0.8]])   # wheel positions in the car [m]
    lateral = rng.uniform(-1.2, 1.2)
    n, mismatches = 0, 0
    for k, s in enumerate(np.arange(2.0, path.length_m - 3.0, 0.02)):        # 2 cm per call (100 Hz at 2 m/s)
        if k == 400:
            fmap.apply_patch(FrictionPatch(patch_id=1, start_m=20.0, length_m=0.5, mu=0.1))
        if k == 900:
            fmap.apply_patch(FrictionPatch(patch_id=1, start_m=20.0, length_m=0.0, mu=0.1))
        lateral = float(np.clip(lateral + rng.normal(0.0, 0.02), -1.7, 1.7))
        x, y, h = path.pose_at(float(s))
        c, sn = math.cos(h), math.sin(h)
        xy = np.array([[x + ox * c - (oy + lateral) * sn, y + ox * sn + (oy + lateral) * c] for ox, oy in offsets])
        got = wf(xy)
        want = [fmap.mu_at1(project(px, py)[0]) for px, py in xy]
        mismatches += int(not np.array_equal(got, want))
        n += 4
    assert mismatches == 0
    assert len(set(fmap.pieces()[1].tolist())) >= 4           # the map really changes along the way
    assert len(calls) < 0.2 * n, (len(calls), n)
