# Interface map of dbc/example_vehicle.dbc: a vehicle DBC of another layout than the project's own
# (Motorola signals, km/h wheel speeds in one frame, g, kPa, clockwise-positive yaw rate and
# steering, E2E profile 5 and counter-only protection, a torque command with constant signals).
# `hil interface check example_vehicle` prints the resolved table.
description: dbc/example_vehicle.dbc (test vehicle of another layout)
dbc: example_vehicle.dbc

inputs:
  WHL_SPD:                                  # four 15-bit km/h signals: omega = v / R (wheel radius)
    protection: {kind: counter, counter: WHL_SPD_AliveCnt}
    signals:
      wheel_speed_fl: {signal: WHL_SPD_FL, unit: km/h}
      wheel_speed_fr: {signal: WHL_SPD_FR, unit: km/h}
      wheel_speed_rl: {signal: WHL_SPD_RL, unit: km/h}
      wheel_speed_rr: {signal: WHL_SPD_RR, unit: km/h}
  VEH_DYN:
    protection: {kind: e2e_profile5, counter: VEH_DYN_Cnt, crc: VEH_DYN_CRC}   # data ID: the DBC's E2EDataID
    signals:
      accel_x: {signal: LongAccel, unit: g}
      accel_y: {signal: LatAccel, unit: g}
      yaw_rate: {signal: YawRateCW, unit: deg/s, sign: -1}     # clockwise positive in this DBC
  OPT_SENSOR:
    protection: {kind: counter, counter: OPT_Cnt}
    signals: {optical_vx: OPT_Vx, optical_vy: OPT_Vy, optical_sideslip: OPT_Beta}
  GNSS_POS:
    signals: {gps_latitude: GNSS_Lat, gps_longitude: GNSS_Lon}
  GNSS_STAT:
    signals: {gps_fix: GNSS_Fix, gps_heading: GNSS_Course, gps_speed: GNSS_Speed}
  DRV_INPUT:
    protection: {kind: e2e_profile5, counter: DRV_Cnt, crc: DRV_CRC}
    timeout_s: 0.1
    signals:
      driver_torque: AccPedTrqDmd
      brake_pedal: BrkPedPos
      steering_wheel_angle: {signal: StrWhlAngCW, sign: -1}
  MOT_STAT:
    protection: {kind: counter, counter: MOT_Cnt}
    signals: {motor_fallback: MOT_Fallback, motor_torque: MOT_TrqAct, motor_speed: MOT_Spd}
  BRK_STAT:
    protection: {kind: counter, counter: BRK_Cnt}
    signals: {brake_fallback: BRK_Fallback, brake_pressure: BRK_MCPress}
  V2X_MU:                                   # sent when a patch arrives: no timeout
    event: true
    protection: {kind: counter, counter: V2X_Cnt}
    signals: {v2x_patch_id: V2X_Id, v2x_start: V2X_Start, v2x_length: V2X_Len, v2x_mu: V2X_Mu}

outputs:
  RCP_MOT_CMD:
    protection: {kind: e2e_profile5, counter: RCP_MOT_Cnt, crc: RCP_MOT_CRC}
    signals: {torque_request: RCP_TrqReq, torque_request_active: RCP_TrqReqVld}
    constants: {RCP_CtrlMode: 2, RCP_GearLimit: 1, RCP_TrqRateLim: 20000}
  RCP_BRK_CMD:
    protection: {kind: e2e_profile5, counter: RCP_BRK_Cnt, crc: RCP_BRK_CRC}
    signals: {brake_request: RCP_PressReq, brake_request_active: RCP_PressReqVld}
  RCP_STATUS:
    signals:
      mode: RCP_Mode
      solver_status: RCP_SolverStat
      controller_id: RCP_CtrlId
      fault_rx_timeout: RCP_FltRxTimeout
      fault_solver: RCP_FltSolver
      fault_controller: RCP_FltController
      solver_time: RCP_SolverTime

lockstep:
  tick: {message: RCP_SYNC_TICK, signals: {tick_index: SyncTick, sim_time: SyncTime}}
  ack: {message: RCP_SYNC_ACK, signals: {tick_index: AckTick, ack_status: AckMode, frames_received: AckFrames}}

xcp:                            # this DBC has its lockstep pair at 0x7F0/0x7F1: the XCP slave uses other IDs
  request_id: 0x6F0             # master -> slave [11-bit CAN ID]
  response_id: 0x6F1            # slave -> master, also the DAQ DTOs
