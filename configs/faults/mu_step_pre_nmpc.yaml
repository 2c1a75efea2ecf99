# Fault matrix: mu_step (full throttle onto mu 0.3; the front wheels reach it at ~0.97 s) with
# pre_nmpc, faults on WHEEL_SPEEDS_FRONT during the low-mu phase. `hil faults mu_step_pre_nmpc`.
# Faults without start_s / end_s use the window below [s]. Keys of a fault: see hil_runtime/faults/inject.py.
description: "mu_step, pre_nmpc, faults on WHEEL_SPEEDS_FRONT in the low-mu phase"
scenario: mu_step
controller: pre_nmpc
start_s: 1.0
end_s: 3.0
rows:
  - {name: clean, faults: []}
  - {name: passive (no fault), controller: passive, faults: []}
  - name: foreign traffic 1000 frames/s (whole run)
    faults: [{type: foreign_traffic, frames_per_s: 1000, start_s: 0.0, end_s: null}]
  - {name: drop 10 % seed 1, faults: [{type: drop, message: WHEEL_SPEEDS_FRONT, rate: 0.1, seed: 1}]}
  - {name: drop 10 % seed 2, faults: [{type: drop, message: WHEEL_SPEEDS_FRONT, rate: 0.1, seed: 2}]}
  - {name: drop 10 % seed 3, faults: [{type: drop, message: WHEEL_SPEEDS_FRONT, rate: 0.1, seed: 3}]}
  - {name: drop 10 % seed 4, faults: [{type: drop, message: WHEEL_SPEEDS_FRONT, rate: 0.1, seed: 4}]}
  - {name: drop 10 % seed 5, faults: [{type: drop, message: WHEEL_SPEEDS_FRONT, rate: 0.1, seed: 5}]}
  - {name: one duplicated frame, faults: [{type: duplicate, message: WHEEL_SPEEDS_FRONT, start_s: 1.5, count: 1}]}
  - {name: counter skip by 2, faults: [{type: counter_skip, message: WHEEL_SPEEDS_FRONT, start_s: 1.5, by: 2}]}
  - {name: drop 50 %, faults: [{type: drop, message: WHEEL_SPEEDS_FRONT, rate: 0.5, seed: 1}]}
  - {name: silence 0.5 s, faults: [{type: silence, message: WHEEL_SPEEDS_FRONT, start_s: 1.5, end_s: 2.0}]}
  - {name: CRC burst 100 ms, faults: [{type: crc_corrupt, message: WHEEL_SPEEDS_FRONT, start_s: 1.5, end_s: 1.6}]}
  - {name: DLC burst 100 ms, faults: [{type: wrong_dlc, message: WHEEL_SPEEDS_FRONT, start_s: 1.5, end_s: 1.6}]}
  - name: out-of-range burst 100 ms
    faults: [{type: out_of_range, message: WHEEL_SPEEDS_FRONT, signal: WheelSpeedFL, start_s: 1.5, end_s: 1.6}]
  - {name: solver failure 200 ms, faults: [{type: solver_failure, start_s: 1.5, end_s: 1.7}]}
  - {name: solver exception 200 ms, faults: [{type: solver_exception, start_s: 1.5, end_s: 1.7}]}
  - {name: NaN plan 200 ms, faults: [{type: nan_plan, start_s: 1.5, end_s: 1.7}]}
  - {name: counter freeze 100 ms, faults: [{type: counter_freeze, message: WHEEL_SPEEDS_FRONT, start_s: 1.5, end_s: 1.6}]}
  - {name: delay 30 ms for 0.5 s, faults: [{type: delay, message: WHEEL_SPEEDS_FRONT, delay_s: 0.03, start_s: 1.5, end_s: 2.0}]}
  - {name: stale payload 0.5 s, faults: [{type: stale_payload, message: WHEEL_SPEEDS_FRONT, start_s: 1.5, end_s: 2.0}]}
  - {name: error frames 100/s, faults: [{type: error_frames, frames_per_s: 100}]}
  - {name: torque requests dropped 20 %, faults: [{type: request_drop, message: MOTOR_TORQUE_REQUEST, rate: 0.2, seed: 1}]}
quick: [clean, foreign traffic 1000 frames/s (whole run), drop 10 % seed 1, one duplicated frame, silence 0.5 s,
        CRC burst 100 ms, solver exception 200 ms, NaN plan 200 ms]
