"""Paths, courses (ISO 3888-2, U-turn, straight), track files and the trajectory judge."""
import math
from pathlib import Path as FsPath

import numpy as np
import pytest

from hil_runtime.config.loader import ConfigError
from hil_runtime.track.courses import Iso3888Line, iso3888_2, iso3888_2_gates, straight, u_turn
from hil_runtime.track.judge import CarBody, car_corners, cones_hit_mask, judge
from hil_runtime.track.path import Path, Segment
from hil_runtime.track.trackfile import load_track

REPO = FsPath(__file__).resolve().parents[1]
W_ISO = 1.674   # vehicle width of the [DERIVED] numbers in vehicle-models.md s.4
L_CAR = 4.1


# ---------------------------------------------------------------- path
def test_arc_curvature_heading_and_end_point():
    R = 10.0
    p = Path.from_segments([Segment.straight(5.0), Segment.arc(R, math.pi), Segment.straight(5.0)])
    mid = np.linspace(5.2, 5.0 + math.pi * R - 0.2, 50)
    np.testing.assert_allclose(p.curvature_at(mid), 1.0 / R, rtol=1e-12)
    assert p.length_m == pytest.approx(10.0 + math.pi * R)
    x, y, h = p.pose_at(5.0 + math.pi * R)
    assert (x, y, h) == pytest.approx((5.0, 2 * R, math.pi), abs=1e-6)
    # right turn by signed curvature + length
    q = Path.from_segments([Segment.arc(curvature_1pm=-0.05, length_m=10.0)])
    assert q.heading_rad[-1] == pytest.approx(-0.5)
    assert q.y_m[-1] < 0


def test_clothoid_curvature_linear_and_position_exact():
    L, k1 = 20.0, 0.1
    p = Path.from_segments([Segment.straight(3.0), Segment.clothoid(L, 0.0, k1),
                            Segment.arc(curvature_1pm=k1, length_m=5.0)])
    s = np.linspace(3.0, 3.0 + L, 41)
    np.testing.assert_allclose(p.curvature_at(s), k1 * (s - 3.0) / L, atol=1e-12)
    assert p.pose_at(3.0 + L).heading_rad == pytest.approx(k1 * L / 2, abs=1e-12)
    # independent fine integration of the clothoid (Fresnel integral), 1e-4 m steps
    u = np.linspace(0.0, L, 200001)
    h = 0.5 * k1 / L * u**2
    xe = 3.0 + np.trapezoid(np.cos(h), u)
    ye = np.trapezoid(np.sin(h), u)
    x, y, _ = p.pose_at(3.0 + L)
    assert (x, y) == pytest.approx((xe, ye), abs=1e-6)


def test_samples_continuous_and_curvature_zero_beyond_ends():
    p = u_turn().path
    steps = np.hypot(np.diff(p.x_m), np.diff(p.y_m))
    assert steps.max() <= 0.1 + 1e-9 and steps.min() > 0.09
    assert np.abs(np.diff(p.heading_rad)).max() <= 0.1 / 10.0 + 1e-9
    assert p.curvature_at(-5.0) == 0.0 and p.curvature_at(p.length_m + 1.0) == 0.0
    k = p.curvature_at(np.array([-1.0, 10.0, 40.0, 200.0]))
    np.testing.assert_allclose(k, [0.0, 0.0, 0.1, 0.0])


def test_project_round_trips_pose_at():
    p = u_turn().path
    rng = np.random.default_rng(1)
    for s in rng.uniform(0.5, p.length_m - 0.5, 60):
        d = rng.uniform(-1.5, 1.5)
        x, y, h = p.pose_at(s)
        px, py = x - d * math.sin(h), y + d * math.cos(h)
        for hint in (None, s + 2.0):
            pr = p.project(px, py, s_hint=hint, yaw_rad=h + 0.1)
            assert pr.s_m == pytest.approx(s, abs=2e-3)
            assert pr.lateral_offset_m == pytest.approx(d, abs=1e-3)
            assert pr.heading_error_rad == pytest.approx(0.1, abs=1e-3)
    # a hint far off still finds the right point (falls back to a global search)
    x, y, _ = p.pose_at(45.0)
    assert p.project(x, y, s_hint=5.0).s_m == pytest.approx(45.0, abs=2e-3)
    # beyond the start: negative s along the tangent
    assert p.project(-2.0, 0.3).s_m == pytest.approx(-2.0)
    assert p.project(-2.0, 0.3).lateral_offset_m == pytest.approx(0.3)
    # vectorised projection agrees
    xs, ys = rng.uniform(0, 35, 200), rng.uniform(-1, 21, 200)
    s_many, lat_many = p.project_many(xs, ys)
    s_one = np.array([p.project(a, b).s_m for a, b in zip(xs, ys)])
    lat_one = np.array([p.project(a, b).lateral_offset_m for a, b in zip(xs, ys)])
    np.testing.assert_allclose(s_many, s_one, atol=1e-9)
    np.testing.assert_allclose(lat_many, lat_one, atol=1e-9)


def test_from_points_circle_curvature():
    a = np.linspace(0.0, math.pi, 2000)
    p = Path.from_points(5.0 * np.sin(a), 5.0 * (1 - np.cos(a)))
    assert p.length_m == pytest.approx(5.0 * math.pi, rel=1e-4)
    np.testing.assert_allclose(p.curvature_1pm[5:-5], 0.2, rtol=2e-3)


# ---------------------------------------------------------------- ISO 3888-2
def test_iso_gate_geometry_matches_reference():
    g1, g3, g5 = iso3888_2_gates(W_ISO)
    assert (g1.y_right_m, g1.y_left_m) == pytest.approx((-1.046, 1.046), abs=5e-4)
    assert (g3.y_right_m, g3.y_left_m) == pytest.approx((2.046, 4.720), abs=5e-4)
    assert (g5.y_right_m, g5.y_left_m) == pytest.approx((-1.046, 1.954), abs=5e-4)
    assert [(g.x_start_m, g.x_end_m) for g in (g1, g3, g5)] == [(0, 12), (25.5, 36.5), (49, 61)]
    assert iso3888_2_gates(2.5, "max")[2].width_m == pytest.approx(1.3 * 2.5 + 0.25)
    assert iso3888_2_gates(1.237, "min")[2].width_m == pytest.approx(1.858, abs=1e-3)


@pytest.fixture(scope="module")
def iso():
    return iso3888_2(W_ISO, line=Iso3888Line(vehicle_length_m=L_CAR))


def test_iso_cones_and_path_layout(iso):
    c = iso.cones_xy
    assert np.all(np.diff(np.sort(np.unique(iso.cones_left_xy[iso.cones_left_xy[:, 0] <= 12, 0]))) <= 3.0 + 1e-9)
    assert {0.0, 12.0, 25.5, 36.5, 49.0, 61.0} <= set(np.round(c[:, 0], 6))
    p = iso.path
    assert p.x_m[0] == pytest.approx(-80.0) and iso.markers["course_start"] == pytest.approx(80.0, abs=1e-3)
    assert np.abs(p.curvature_at(np.linspace(0, 70, 100))).max() < 1e-9  # straight approach
    assert np.abs(p.curvature_1pm).max() < 0.06  # smooth: R > 16 m everywhere
    left, right = iso.lane_limit_polylines()
    assert len(left) == 3 and len(right) == 3


@pytest.mark.parametrize("line", ["min_curvature", "lane_centres"])
def test_iso_reference_path_clears_all_cones(line):
    tr = iso3888_2(W_ISO, line=Iso3888Line(vehicle_length_m=L_CAR, reference_line=line))
    p = tr.path
    r = judge(tr, p.x_m, p.y_m, p.heading_rad, L_CAR, W_ISO)
    assert r.cones_hit == 0 and not r.left_lane
    assert r.max_lateral_deviation_m < 1e-3


@pytest.mark.slow
def test_iso_peak_curvature_weight_lowers_the_peak_and_still_clears_the_cones(iso):
    """The L-infinity term spreads the turning: a lower peak |K| (a higher V_max of (16)) for a
    little more integral of K^2, the body still clear of every cone."""
    tr = iso3888_2(W_ISO, line=Iso3888Line(vehicle_length_m=L_CAR, peak_curvature_weight=10.0))
    k0, k1 = np.abs(iso.path.curvature_1pm), np.abs(tr.path.curvature_1pm)
    assert k1.max() < 0.85 * k0.max()
    assert np.sum(k1**2) > np.sum(k0**2)                      # the integral term gave way, not free
    p = tr.path
    r = judge(tr, p.x_m, p.y_m, p.heading_rad, L_CAR, W_ISO)
    assert r.cones_hit == 0 and not r.left_lane


def test_iso_corner_cutting_path_hits_cones(iso):
    # a lane change that starts 4 m early (inside section 1) and ends 3 m early
    x = np.arange(-20.0, 80.0, 0.05)
    g1, g3, g5 = iso.gates
    u = np.clip((x - 8.0) / 14.5, 0, 1)
    y = g3.centre_m * (10 * u**3 - 15 * u**4 + 6 * u**5)
    yaw = np.arctan(np.gradient(y, x))
    r = judge(iso, x, y, yaw, L_CAR, W_ISO)
    assert r.cones_hit >= 1 and r.left_lane
    assert all(iso.cones_xy[i, 0] <= 12.0 for i in r.hit_cone_indices)   # sec.-1 cones
    assert r.max_outside_m > 0.1
    assert r.max_lateral_deviation_m > 0.5


def test_judge_counts_each_cone_once_and_uses_radius():
    cones = np.array([[0.0, 0.0], [0.0, 1.1], [10.0, 0.0]])
    # car centred on the first cone for 100 samples; second cone 1.1 m left: width 2 -> gap 0.1
    x, y, yaw = np.zeros(100), np.zeros(100), np.zeros(100)
    m = cones_hit_mask(cones, x, y, yaw, CarBody(4.0, 2.0), cone_radius_m=0.09)
    assert m.any(axis=0).tolist() == [True, False, False]
    m = cones_hit_mask(cones, x, y, yaw, CarBody(4.0, 2.0), cone_radius_m=0.11)
    assert m.any(axis=0).tolist() == [True, True, False]
    # rotated 90 deg: the car is 4 m across y now and reaches the second cone
    m = cones_hit_mask(cones, x, y, yaw + math.pi / 2, CarBody(4.0, 2.0), cone_radius_m=0.01)
    assert m.any(axis=0).tolist() == [True, True, False]
    c = car_corners(0.0, 0.0, 0.0, 4.0, 2.0, ref_to_front_m=3.0)[0]
    np.testing.assert_allclose(c, [[3, 1], [3, -1], [-1, -1], [-1, 1]])


# ---------------------------------------------------------------- U-turn, straight
def test_u_turn_geometry_and_lane():
    tr = u_turn(entry_length_m=28.5, radius_m=10.0, exit_length_m=30.0, lane_width_m=3.5)
    assert tr.markers["arc_start"] == pytest.approx(28.5)
    assert tr.markers["arc_end"] == pytest.approx(28.5 + math.pi * 10.0)   # ~60 m, as in the paper
    x, y, h = tr.path.pose_at(tr.markers["arc_end"])
    assert (x, y, h) == pytest.approx((28.5, 20.0, math.pi), abs=1e-6)
    assert tr.path.pose_at(tr.path.length_m).x_m == pytest.approx(-1.5, abs=1e-6)
    left, right = tr.lane_limit_polylines()
    apex = np.hypot(left[0][:, 0] - 28.5, left[0][:, 1] - 10.0)
    assert apex[(left[0][:, 0] > 29)].min() == pytest.approx(10.0 - 1.75, abs=1e-6)   # inner limit
    # a car driven 1.0 m left of the centre line: width 1.4 -> stays in (1.7 < 1.75); 1.2 m -> out
    for d, out in ((1.0, False), (1.2, True)):
        s = np.arange(0.0, tr.path.length_m, 0.2)
        px, py, ph = tr.path.pose_at(s)
        r = judge(tr, px - d * np.sin(ph), py + d * np.cos(ph), ph, 2.3, 1.4)
        assert r.left_lane is out
        assert r.max_lateral_deviation_m == pytest.approx(d, abs=1e-3)
    assert straight(150.0).path.length_m == pytest.approx(150.0)


# ---------------------------------------------------------------- track files
def test_track_files_load():
    u = load_track(REPO / "configs/tracks/u_turn.yaml")
    ref = u_turn()
    assert u.path.length_m == pytest.approx(ref.path.length_m)
    np.testing.assert_allclose(u.path.y_m, ref.path.y_m, atol=1e-12)
    assert u.lane_width_m == 3.5 and u.markers["arc_end"] == pytest.approx(ref.markers["arc_end"])
    s = load_track(REPO / "configs/tracks/straight.yaml")
    assert s.path.length_m == pytest.approx(200.0)
    iso = load_track(REPO / "configs/tracks/iso3888_2.yaml", vehicle_width_m=W_ISO)
    assert iso.gates[1].y_left_m == pytest.approx(4.720, abs=5e-4)
    with pytest.raises(ConfigError, match="vehicle_width_m"):
        load_track(REPO / "configs/tracks/iso3888_2.yaml")


def test_track_file_errors_name_key_path(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("name: x\ncourse: segments\nlane_width_m: 3.5\nsegments:\n"
                 "  - {type: straight, length_m: 10}\n  - {type: arc, radius_m: -3, angle_deg: 90}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: segments\[1\].radius_m"):
        load_track(f)
    f.write_text("name: x\ncourse: segments\nlane_width_m: 3.5\nsegments:\n  - {type: straigth, length_m: 10}\n")
    with pytest.raises(ConfigError, match=r"segments\[0\].type"):
        load_track(f)
    f.write_text("name: x\ncourse: iso3888_2\niso3888_2: {vehicle_width_m: 1.7, peak_curvature_weight: -1}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: iso3888_2.peak_curvature_weight"):
        load_track(f)
    f.write_text("name: x\ncourse: segments\nsegments:\n  - {type: straight, length_m: 10}\n")
    with pytest.raises(ConfigError, match="lane_width_m"):
        load_track(f)
