"""Human-readable run summaries."""
from __future__ import annotations


def _driven_slip(m: dict, drivetrain: str) -> str:
    """The driven wheels' peak slip after the drop, named by axle (awd: the worst, then both)."""
    if drivetrain == "awd":
        return (f"peak driven-wheel slip {m['peak_driven_slip_after_drop']:.3f} (front "
                f"{m['peak_front_slip_after_drop']:.3f}, rear {m['peak_rear_slip_after_drop']:.3f})")
    axle = "rear" if drivetrain == "rwd" else "front"
    return f"peak {axle} slip {m.get('peak_driven_slip_after_drop', m['peak_front_slip_after_drop']):.3f}"


def _fmt_metrics(m: dict, drivetrain: str = "fwd") -> str:
    if "peak_front_slip_after_drop" in m:
        wheels = {"awd": "driven wheels", "rwd": "rear wheels"}.get(drivetrain, "front wheels")
        tangential = m.get("peak_driven_wheel_tangential_mps", m.get("peak_front_wheel_tangential_mps", float("nan")))
        return (f"{_driven_slip(m, drivetrain)} after the mu drop "
                f"(t = {m['t_low_mu_s']:.2f} s), time > 0.1: {m['time_above_threshold_s']:.2f} s, "
                f"speed {3.6 * m['final_speed_mps']:.1f} km/h at the end, "
                f"{wheels} up to {3.6 * tangential:.1f} km/h, "
                f"distance in {m.get('distance_window_s', 3.0):.3g} s {m['distance_3s_m']:.1f} m")
    if "entry_speed_kph" in m:
        onset = m.get("intervention_onset_s_m", float("nan"))
        release = m.get("intervention_release_s_m", float("nan"))
        brake = (f"intervenes from s = {onset:.1f} m to {release:.1f} m" if onset == onset
                 else "no intervention")
        return (f"course entry {m['entry_speed_kph']:.1f} km/h, max in course {m['max_speed_course_kph']:.1f} km/h "
                f"(V - V_max <= {m['max_V_minus_Vmax_course_mps']:+.2f} m/s), "
                f"max|beta| {m['max_abs_beta_deg']:.1f} deg, "
                f"max|alpha_R| {m['max_abs_alpha_R_deg']:.1f} deg, cones hit {m['cones_hit']}, "
                f"{'LEFT the lane' if m['left_lane'] else 'stayed in the lane'} "
                f"(max deviation {m['max_lateral_deviation_m']:.2f} m), {brake}")
    return ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in m.items())


def print_summary(res, baseline=None) -> None:
    s = res.summary
    rt, sim = s["runtime"], s["sim"]
    dt = s.get("vehicle", {}).get("drivetrain", "fwd")
    print(f"\n{res.controller}: {_fmt_metrics(s['metrics'], dt) if 'metrics' in s else s.get('metrics_error', '')}")
    if baseline is not None:
        print(f"passive : {_fmt_metrics(baseline.summary['metrics'], dt)}")
        a = s["metrics"].get("peak_driven_slip_after_drop")
        b = baseline.summary["metrics"].get("peak_driven_slip_after_drop")
        if a is not None and b is not None and a == a and b == b:
            print(f"-> {res.controller} peak slip is {b / max(a, 1e-9):.1f}x lower than passive")
    print(f"ticks {rt['ticks']} ({s['sim_time_s']:.1f} s simulated in {s['wall_time_s']:.1f} s wall, "
          f"{s['real_time_factor']:.1f}x real time), overruns {rt['overruns']}")
    print(f"frames: runtime received {rt['frames_rx']}, sent {rt['frames_tx']}, rejected {rt['frames_rejected']}; "
          f"simulator sent {sim['frames_tx']}; lost acks {len(sim['lost_acks'])}; "
          f"solver failures {rt['solver_failures']}; deepest mode {rt['deepest_mode']}, "
          f"backup/limp entries {rt['fallback_entries']}")
    v2x, gw, rx = rt.get("v2x", {}), sim.get("v2x_gateway") or {}, rt.get("rx", {})
    sensors = "perfect" if res.scenario.perfect_sensors else "realistic"
    print(f"V2X: {v2x.get('patches_rx', 0)} authentic patches received ({gw.get('patches_lost', 0)} lost on the way, "
          f"{rx.get('secoc_auth_errors', 0) + rx.get('secoc_stale', 0)} rejected, {v2x.get('expired', 0)} expired)"
          f"{', map a priori' if res.scenario.friction.known_to_runtime else ''}; sensors {sensors} "
          f"({sim.get('sensor_dropouts', 0)} frames dropped)")
    nmpc = rt.get("solver")
    if nmpc:
        if nmpc["qp_interface"] == "direct":
            stages = f" to {nmpc['cond_stages']} stages" if nmpc["condensing"] == "partial" else ""
            soft = ", slacks as soft constraints" if nmpc.get("soft_slacks") else ""
            qp = f"HPIPM direct, {nmpc['condensing']} condensing{stages}{soft}, {nmpc['hpipm']}"
        else:
            qp = f"{nmpc['qp_solver']} through casadi's conic interface"
        print(f"NMPC N = {nmpc['horizon_steps']}: model functions {nmpc['model_functions']}; QP {qp}")
    print(f"files in {res.out_dir}:")
    for name, p in res.files.items():
        print(f"  {name:<14} {p}")
    if "recording" in res.files:
        print(f"open the recording: rerun {res.files['recording']}   (or: hil view {res.files['recording']})")
    log = res.files['bus_log']
    dbc = rt.get("dbc") or "dbc/hil_vehicle.dbc"          # the DBC(s) the run's interface map spoke
    if not isinstance(dbc, str):
        dbc = dbc[0]                                      # cantools decodes with one DBC: the car's own
    decode = (f"cantools decode {dbc} < {log}" if str(log).endswith(".log")   # candump text only
              else f"python -m can.logconvert {log} bus.log, then cantools decode {dbc} < bus.log")
    print(f"replay the bus: python -m can.player -i virtual {log}; decode: {decode}")
