# Interface map of the project's own DBC: which DBC signal carries each logical input and output
# of the runtime (names and units: `hil interface check hil_vehicle` or hil_runtime/interface/catalogue.py).
# Copy this file for your vehicle's DBC and change the right-hand sides.
description: dbc/hil_vehicle.dbc, the protocol of the simulated vehicle ECU
dbc: hil_vehicle.dbc

inputs:                         # frames the runtime receives; timeouts: TimeoutFactor x GenMsgCycleTime
  WHEEL_SPEEDS_FRONT:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}     # data ID: the DBC's E2EDataID
    signals: {wheel_speed_fl: WheelSpeedFL, wheel_speed_fr: WheelSpeedFR}
  WHEEL_SPEEDS_REAR:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {wheel_speed_rl: WheelSpeedRL, wheel_speed_rr: WheelSpeedRR}
  IMU_ACCEL:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {accel_x: AccelX, accel_y: AccelY, accel_z: AccelZ}
  IMU_RATES:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {yaw_rate: YawRate, roll_rate: RollRate, pitch_rate: PitchRate}
  OPTICAL_SENSOR:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {optical_vx: VelocityX, optical_vy: VelocityY, optical_sideslip: SideslipAngle}
  GPS_LATITUDE:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {gps_latitude: Latitude, gps_fix: FixType, gps_satellites: Satellites}
  GPS_LONGITUDE:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {gps_longitude: Longitude}
  GPS_VELOCITY:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {gps_heading: Heading, gps_speed: SpeedOverGround, gps_hdop: HDOP}
  DRIVER_DEMAND:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {driver_torque: DriverTorqueRequest, brake_pedal: BrakePedal, steering_wheel_angle: SteeringWheelAngle}
  MOTOR_STATUS:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {motor_fallback: FallbackActive, motor_torque: MotorTorqueActual, motor_speed: MotorSpeed}
  MOTOR_STATUS_REAR:            # awd only (a vehicle with one motor leaves the _rear bindings out: not sent)
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {motor_fallback_rear: FallbackActive, motor_torque_rear: MotorTorqueActual, motor_speed_rear: MotorSpeed,
              driver_torque_rear: DriverTorqueRear}
  BRAKE_STATUS:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {brake_fallback: FallbackActive, brake_pressure: MasterCylinderPressure}
  V2X_FRICTION_PATCH:           # event frame: no timeout; CAN FD, AUTOSAR SecOC (key: $HIL_V2X_KEY)
    protection: {kind: secoc, freshness: FreshnessValue, mac: Authenticator}
    signals: {v2x_patch_id: PatchId, v2x_start: StartDistance, v2x_length: PatchLength, v2x_mu: Mu}

outputs:                        # frames the runtime sends, at GenMsgCycleTime
  MOTOR_TORQUE_REQUEST:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {torque_request_active: TorqueRequestActive, torque_request: TorqueRequest}
  MOTOR_TORQUE_REQUEST_REAR:    # awd only: the rear motor's request (MOTOR_TORQUE_REQUEST is the front one's)
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {torque_request_rear_active: TorqueRequestActive, torque_request_rear: TorqueRequest}
  BRAKE_PRESSURE_REQUEST:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals: {brake_request_active: PressureRequestActive, brake_request: PressureRequest}
  RUNTIME_STATUS:
    protection: {kind: e2e_profile2, counter: Counter, crc: CRC}
    signals:
      mode: Mode
      solver_time: SolverTime
      solver_status: SolverStatus
      controller_id: ControllerId
      fault_rx_timeout: FaultRxTimeout
      fault_rx_e2e: FaultRxE2E
      fault_bad_value: FaultBadValue
      fault_solver: FaultSolver
      fault_overrun: FaultOverrun
      fault_bus_error: FaultBusError
      fault_lockstep: FaultLockstep
      fault_config: FaultConfig
      overrun_count: OverrunCount
      fault_vehicle_fallback: FaultVehicleFallback
      fault_controller: FaultController

lockstep:                       # the sync pair of lockstep runs with the simulated vehicle ECU
  tick: {message: SIM_TICK, signals: {tick_index: TickIndex, sim_time: SimTime}}
  ack: {message: RUNTIME_ACK, signals: {tick_index: TickIndex, ack_status: AckStatus, frames_received: FramesReceived}}

xcp:                            # the runtime's XCP-on-CAN slave (`hil run --xcp`, `hil a2l`, `hil cal`)
  request_id: 0x7F0             # master -> slave [11-bit CAN ID]
  response_id: 0x7F1            # slave -> master, also the DAQ DTOs
