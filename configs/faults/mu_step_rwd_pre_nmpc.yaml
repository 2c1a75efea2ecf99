# Fault matrix: mu_step_rwd (the mu_step road with the rear-driven Tesla Model 3; its rear, driven wheels
# reach mu 0.3 at ~1.3 s) with pre_nmpc, the faults of mu_step_pre_nmpc.yaml on WHEEL_SPEEDS_REAR, the
# driven wheels' frame, during the low-mu phase. `hil faults mu_step_rwd_pre_nmpc`. The expectations are
# the front-driven car's (the same receive rules, the same seeds: the same frames lost); what differs is
# said at the row. Keys: see mu_step_pre_nmpc.yaml.
description: "mu_step_rwd (Tesla Model 3 RWD), pre_nmpc, faults on WHEEL_SPEEDS_REAR (its driven wheels) in the low-mu phase"
scenario: mu_step_rwd
controller: pre_nmpc
start_s: 1.0
end_s: 3.0
rows:
  - {name: clean, faults: [],
     expect: {detected: false, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: null}}
  - {name: passive (no fault), controller: passive, faults: [],
     expect: {detected: false, tier: PASSTHROUGH, first_flag_ticks: null, ticks_to_active: null}}
  - name: foreign traffic 1000 frames/s (whole run)
    faults: [{type: foreign_traffic, frames_per_s: 1000, start_s: 0.0, end_s: null}]
    expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: null}
  - {name: drop 10 % seed 1, faults: [{type: drop, message: WHEEL_SPEEDS_REAR, rate: 0.1, seed: 1}],
     expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
  - {name: drop 10 % seed 2, faults: [{type: drop, message: WHEEL_SPEEDS_REAR, rate: 0.1, seed: 2}],
     expect: {detected: true, tier: DEGRADED, first_flag_ticks: 65, ticks_to_active: 0}}
  - {name: drop 10 % seed 3, faults: [{type: drop, message: WHEEL_SPEEDS_REAR, rate: 0.1, seed: 3}],
     expect: {detected: true, tier: DEGRADED, first_flag_ticks: 168, ticks_to_active: 0}}
  - {name: drop 10 % seed 4, faults: [{type: drop, message: WHEEL_SPEEDS_REAR, rate: 0.1, seed: 4}],
     expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
  - {name: drop 10 % seed 5, faults: [{type: drop, message: WHEEL_SPEEDS_REAR, rate: 0.1, seed: 5}],
     expect: {detected: true, tier: DEGRADED, first_flag_ticks: 8, ticks_to_active: 0}}
  - {name: one duplicated frame, faults: [{type: duplicate, message: WHEEL_SPEEDS_REAR, start_s: 1.5, count: 1}],
     expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
  - {name: counter skip by 2, faults: [{type: counter_skip, message: WHEEL_SPEEDS_REAR, start_s: 1.5, by: 2}],
     expect: {detected: true, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
  - {name: drop 50 %, faults: [{type: drop, message: WHEEL_SPEEDS_REAR, rate: 0.5, seed: 1}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 5, ticks_to_active: 1}}
  - {name: silence 0.5 s, faults: [{type: silence, message: WHEEL_SPEEDS_REAR, start_s: 1.5, end_s: 2.0}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 1, ticks_to_active: 2}}
  - {name: CRC burst 100 ms, faults: [{type: crc_corrupt, message: WHEEL_SPEEDS_REAR, start_s: 1.5, end_s: 1.6}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 3}}
  - {name: DLC burst 100 ms, faults: [{type: wrong_dlc, message: WHEEL_SPEEDS_REAR, start_s: 1.5, end_s: 1.6}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 3}}
  - name: out-of-range burst 100 ms
    faults: [{type: out_of_range, message: WHEEL_SPEEDS_REAR, signal: WheelSpeedRL, start_s: 1.5, end_s: 1.6}]
    expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 3}
  - {name: solver failure 200 ms, faults: [{type: solver_failure, start_s: 1.5, end_s: 1.7}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 1}}
  - {name: solver exception 200 ms, faults: [{type: solver_exception, start_s: 1.5, end_s: 1.7}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 1}}
  - {name: NaN plan 200 ms, faults: [{type: nan_plan, start_s: 1.5, end_s: 1.7}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 0, ticks_to_active: 1}}
  - {name: counter freeze 100 ms, faults: [{type: counter_freeze, message: WHEEL_SPEEDS_REAR, start_s: 1.5, end_s: 1.6}],
     expect: {detected: true, tier: BACKUP, first_flag_ticks: 2, ticks_to_active: 2}}
  - {name: delay 30 ms for 0.5 s, faults: [{type: delay, message: WHEEL_SPEEDS_REAR, delay_s: 0.03, start_s: 1.5, end_s: 2.0}],
     expect: {detected: true, tier: DEGRADED, first_flag_ticks: 1, ticks_to_active: 0}}
  # undetected by design: a stuck sensor with a live counter and CRC; the vehicle's window tolerates 20 % lost requests
  - {name: stale payload 0.5 s, faults: [{type: stale_payload, message: WHEEL_SPEEDS_REAR, start_s: 1.5, end_s: 2.0}],
     expect: {detected: false, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
  - {name: error frames 100/s, faults: [{type: error_frames, frames_per_s: 100}],
     expect: {detected: true, tier: DEGRADED, first_flag_ticks: 1, ticks_to_active: 12}}
  - {name: torque requests dropped 20 %, faults: [{type: request_drop, message: MOTOR_TORQUE_REQUEST, rate: 0.2, seed: 1}],
     expect: {detected: false, tier: ACTIVE, first_flag_ticks: null, ticks_to_active: 0}}
quick: [clean, foreign traffic 1000 frames/s (whole run), drop 10 % seed 1, one duplicated frame, silence 0.5 s,
        CRC burst 100 ms, solver exception 200 ms, NaN plan 200 ms]
