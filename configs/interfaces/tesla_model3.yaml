# Interface map of a Tesla Model 3's vehicle bus as opendbc describes it: tesla_model3_party.dbc from the
# opendbc package, UNMODIFIED (no GenMsgCycleTime: the cycle times below), plus dbc/tesla_model3_party_hil_addon.dbc
# for what the car does not carry (IMU, optical sideslip sensor, GNSS, brake and motor status, V2X, the
# runtime's requests and status). Tesla's own checksum (opendbc's tesla_checksum: byte sum with the frame ID)
# and counters protect every car frame; the add-on's frames use the same. The lockstep pair comes from
# dbc/hil_lockstep.dbc (no lockstep: section). `hil interface check tesla_model3` prints the resolved table;
# `hil interface check tesla_model3 --log LOG` checks a recorded log against it.
# The vehicle parameters (wheel radius, gear ratio, torque limits) are the scenario's, not the car's.
description: Tesla Model 3 (opendbc tesla_model3_party.dbc, unmodified) + hil add-on DBC
dbc: [opendbc:tesla_model3_party.dbc, tesla_model3_party_hil_addon.dbc]

inputs:
  ESP_wheelSpeeds:                          # four 13-bit km/h signals: omega = v / R
    cycle_s: 0.01
    protection: {kind: tesla, counter: ESP_wheelSpeedsCounter, crc: ESP_wheelSpeedsChecksum}   # checksum in byte 7
    signals:
      wheel_speed_fl: ESP_wheelSpeedFrL
      wheel_speed_fr: ESP_wheelSpeedFrR
      wheel_speed_rl: ESP_wheelSpeedReL
      wheel_speed_rr: ESP_wheelSpeedReR
  DI_torque:                                # checksum in byte 0, counter in byte 1 (not AUTOSAR profile 2)
    cycle_s: 0.01
    protection: {kind: tesla, counter: DI_torqueCounter, crc: DI_torqueChecksum}
    signals:
      motor_torque: DI_torqueActual                           # -4096 raw = SNA (VAL_): no value
      motor_speed: {signal: DI_axleSpeed, at: wheel}          # RPM of the axle: x gear ratio = motor
  DI_systemStatus:
    cycle_s: 0.02
    protection: {kind: tesla, counter: DI_systemStatusCounter, crc: DI_systemStatusChecksum}
    signals:
      driver_torque: {signal: DI_accelPedalPos, table: [[0, 0], [100, 280]]}   # pedal % -> Nm (TELL EV's 280 Nm)
      brake_pedal: {signal: DI_brakePedalState, switch: {raw: 1, value: 100}}  # OFF / ON (2 INVALID: no value)
  SCCM_steeringAngleSensor:                 # its Crc is no algorithm opendbc knows: the counter only
    cycle_s: 0.01
    protection: {kind: counter, counter: SCCM_steeringAngleCounter}
    signals:
      steering_wheel_angle: {signal: SCCM_steeringAngle, valid: {signal: SCCM_steeringAngleValidity, values: [1]}}
  HIL_imu:
    protection: {kind: tesla, counter: HIL_imuCounter, crc: HIL_imuChecksum}
    signals: {accel_x: HIL_accelX, accel_y: HIL_accelY, yaw_rate: HIL_yawRate}
  HIL_optical:
    protection: {kind: tesla, counter: HIL_opticalCounter, crc: HIL_opticalChecksum}
    signals: {optical_vx: HIL_opticalVx, optical_vy: HIL_opticalVy, optical_sideslip: HIL_opticalBeta}
  HIL_gnssPosition:
    signals: {gps_latitude: HIL_gnssLatitude, gps_longitude: HIL_gnssLongitude}
  HIL_gnssStatus:
    protection: {kind: tesla, counter: HIL_gnssStatusCounter, crc: HIL_gnssStatusChecksum}
    signals: {gps_fix: HIL_gnssFix, gps_speed: HIL_gnssSpeed, gps_heading: HIL_gnssHeading}
  HIL_brakeStatus:
    protection: {kind: tesla, counter: HIL_brakeStatusCounter, crc: HIL_brakeStatusChecksum}
    signals: {brake_fallback: HIL_brakeFallback, brake_pressure: HIL_masterCylinderPressure}
  HIL_motorStatus:
    protection: {kind: tesla, counter: HIL_motorStatusCounter, crc: HIL_motorStatusChecksum}
    signals: {motor_fallback: HIL_motorFallback}
  HIL_v2xFrictionPatch:                     # event frame; CAN FD, AUTOSAR SecOC (key: $HIL_V2X_KEY)
    protection: {kind: secoc, freshness: HIL_v2xFreshness, mac: HIL_v2xMac}
    signals: {v2x_patch_id: HIL_v2xPatchId, v2x_start: HIL_v2xStart, v2x_length: HIL_v2xLength, v2x_mu: HIL_v2xMu}

outputs:
  HIL_torqueRequest:
    protection: {kind: tesla, counter: HIL_torqueRequestCounter, crc: HIL_torqueRequestChecksum}
    signals: {torque_request_active: HIL_torqueRequestActive, torque_request: HIL_torqueRequest}
  HIL_brakeRequest:
    protection: {kind: tesla, counter: HIL_brakeRequestCounter, crc: HIL_brakeRequestChecksum}
    signals: {brake_request_active: HIL_brakeRequestActive, brake_request: HIL_brakeRequest}
  HIL_status:
    protection: {kind: tesla, counter: HIL_statusCounter, crc: HIL_statusChecksum}
    signals:
      mode: HIL_mode
      solver_time: HIL_solverTime
      solver_status: HIL_solverStatus
      controller_id: HIL_controllerId
      fault_rx_timeout: HIL_faultRxTimeout
      fault_rx_e2e: HIL_faultRxE2E
      fault_bad_value: HIL_faultBadValue
      fault_solver: HIL_faultSolver
      fault_overrun: HIL_faultOverrun
      fault_bus_error: HIL_faultBusError
      fault_lockstep: HIL_faultLockstep
      fault_config: HIL_faultConfig
      overrun_count: HIL_overrunCount
      fault_vehicle_fallback: HIL_faultVehicleFallback
      fault_controller: HIL_faultController
