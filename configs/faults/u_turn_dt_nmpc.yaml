# Fault matrix: u_turn (Twizy, 10 m radius, arc from s = 28.5 m, entered at ~2.5 s) with dt_nmpc,
# faults on the sensor messages it needs (optical sensor, wheel speeds, yaw rate) while it brakes
# into the curve. `hil faults u_turn_dt_nmpc`.
# expect: what each row must give (as in mu_step_pre_nmpc.yaml; tested in tests/test_fault_tolerance.py).
# Losing the speed sources all at once leaves speed and position unknown: LIMP.
description: "u_turn, dt_nmpc, faults on its sensor messages on the approach and in the curve"
scenario: u_turn
controller: dt_nmpc
start_s: 1.5
end_s: 4.0
rows:
  - {name: clean, faults: [],
     expect: {detected: false, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: null}}
  - name: foreign traffic 1000 frames/s (whole run)
    faults: [{type: foreign_traffic, frames_per_s: 1000, start_s: 0.0, end_s: null}]
    expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: null}
  - {name: drop 10 % OPTICAL_SENSOR, faults: [{type: drop, message: OPTICAL_SENSOR, rate: 0.1, seed: 1}],
     expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
  - {name: drop 10 % WHEEL_SPEEDS_REAR, faults: [{type: drop, message: WHEEL_SPEEDS_REAR, rate: 0.1, seed: 1}],
     expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
  - {name: one duplicated IMU_RATES frame, faults: [{type: duplicate, message: IMU_RATES, start_s: 2.0, count: 1}],
     expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
  - {name: drop 50 % OPTICAL_SENSOR, faults: [{type: drop, message: OPTICAL_SENSOR, rate: 0.5, seed: 1}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 5, ticks_to_active: 0}}
  - {name: silence 0.5 s OPTICAL_SENSOR, faults: [{type: silence, message: OPTICAL_SENSOR, start_s: 2.0, end_s: 2.5}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 1, ticks_to_active: 2}}
  - {name: silence 0.5 s IMU_RATES, faults: [{type: silence, message: IMU_RATES, start_s: 2.0, end_s: 2.5}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 1, ticks_to_active: 2}}
  - {name: CRC burst 100 ms WHEEL_SPEEDS_FRONT, faults: [{type: crc_corrupt, message: WHEEL_SPEEDS_FRONT, start_s: 2.0, end_s: 2.1}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 3}}
  - name: out-of-range burst 100 ms OPTICAL_SENSOR
    faults: [{type: out_of_range, message: OPTICAL_SENSOR, signal: VelocityX, start_s: 2.0, end_s: 2.1}]
    expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 3}
  - {name: solver failure 0.5 s, faults: [{type: solver_failure, start_s: 2.0, end_s: 2.5}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 1}}
  - {name: solver exception 0.5 s, faults: [{type: solver_exception, start_s: 2.0, end_s: 2.5}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 1}}
  - {name: NaN plan 0.5 s, faults: [{type: nan_plan, start_s: 2.0, end_s: 2.5}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 1}}
  - name: all sensors silent 0.3 s (LIMP)
    faults: [{type: silence, message: OPTICAL_SENSOR, start_s: 2.0, end_s: 2.3},
             {type: silence, message: WHEEL_SPEEDS_FRONT, start_s: 2.0, end_s: 2.3},
             {type: silence, message: WHEEL_SPEEDS_REAR, start_s: 2.0, end_s: 2.3}]
    expect: {detected: true, tier: LIMP, first_flag_ticks: 1, ticks_to_active: 2}
quick: [clean, silence 0.5 s OPTICAL_SENSOR, solver exception 0.5 s]
