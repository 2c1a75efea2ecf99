# Interface map of a VW MQB car's powertrain bus as opendbc describes it: vw_mqb.dbc from the opendbc package,
# UNMODIFIED. It fails cantools' strict load (PLA_01's PLA_Bremsmoment overlaps PLA_Bremsverzoegerung and
# PLA_Anf_Bremsverzoegerung: alternative layouts of one field, no DBC multiplexer): it loads non-strict, and
# `hil interface check vw_mqb` lists the overlaps as warnings (PLA_01 is not mapped).
# dbc/vw_mqb_hil_addon.dbc carries what the car does not (optical sideslip sensor, GNSS, motor speed, motor and
# brake fallback flags, V2X, the runtime's requests and status). The lockstep pair comes from
# dbc/hil_lockstep.dbc (no lockstep: section).
#
# Protection: the car's frames carry VW's AUTOSAR E2E profile 2 (CRC8 0x2F in byte 0 over bytes 1..7 plus one
# data ID per counter value, 4-bit counter in the low nibble of byte 1); kind vw_mqb is opendbc's own
# volkswagen_mqb_meb_checksum with the DataIDLists opendbc keeps in VOLKSWAGEN_MQB_MEB_CONSTANTS
# (opendbc/car/volkswagen/mqbcan.py). The add-on's frames: profile 2 with the DBC's E2EDataID.
#
# Cycle times: vw_mqb.dbc has no GenMsgCycleTime. Sources: opendbc 0.3.1 safety/modes/volkswagen_mqb.h (RX
# checks: ESP_19 100 Hz, ESP_05 50 Hz, Motor_20 50 Hz) and openpilot's selfdrive/car/volkswagen/carstate.py
# (CANParser checks before opendbc moved to measured rates: LWI_01 100 Hz, ESP_02 50 Hz). Motor_11's 10 ms is
# an ASSUMPTION (neither gives it). Timeouts: 5 cycles (the runtime's default).
#
# Sign conventions (openpilot's VW carstate: value * (1, -1)[VZ]): a VZ ("Vorzeichen") bit of 1 = negative;
# LWI_01 with VZ = 1 is a right turn of the wheel (steeringAngleDeg < 0, left positive as here), ESP_02's
# ESP_VZ_Gierrate = 1 a clockwise yaw (yawRate < 0, ISO 8855 counter-clockwise positive as here).
# Qualifiers: VW's QBits are set for a substitute value, init or fault ("Gesetzt bei Ersatzwert, Init oder
# Fehler", VW's signal description of ESP_QBit_Gierrate), so 0 is the valid value; a set one drops the frame.
# The vehicle parameters (wheel radius, gear ratio, torque limits) are the scenario's, not the car's.
description: VW MQB (opendbc vw_mqb.dbc, unmodified, non-strict) + hil add-on DBC
dbc: [opendbc:vw_mqb.dbc, vw_mqb_hil_addon.dbc]

inputs:
  ESP_19:                                   # 0xB2, ABS/ESP J104; no CRC and no counter in this frame
    cycle_s: 0.01                           # 100 Hz: opendbc safety volkswagen_mqb.h (MSG_ESP_19, 100U)
    signals:                                # four 16-bit Unit_KiloMeterPerHour (km/h, 0.0075, 0..491.49,
      wheel_speed_fl: ESP_VL_Radgeschw_02   #   unsigned: no reverse): omega = v / R (the scenario's R)
      wheel_speed_fr: ESP_VR_Radgeschw_02   # VL/VR/HL/HR: vorne/hinten links/rechts
      wheel_speed_rl: ESP_HL_Radgeschw_02
      wheel_speed_rr: ESP_HR_Radgeschw_02
  ESP_02:                                   # 0x101, ABS/ESP J104; DataIDList [0xAA] * 16 (opendbc)
    cycle_s: 0.02                           # 50 Hz: openpilot VW carstate (("ESP_02", 50)); its a_x is valid a
    #                                         tick after the 100 Hz frames (E2E INIT: 2 frames): the traction NMPC
    #                                         takes the measured motor torque for its loads until then
    protection: {kind: vw_mqb, counter: COUNTER, crc: CHECKSUM}
    signals:
      yaw_rate:                             # Unit_DegreOfArcPerSecon (deg/s, 0.01, 0..163.82) magnitude -> rad/s
        signal: ESP_Gierrate
        sign: {signal: ESP_VZ_Gierrate, negative: 1}              # 1 = clockwise (negative)
        valid: {signal: ESP_QBit_Gierrate, values: [0]}           # QBit set = substitute / init / fault
      accel_x:                              # Unit_MeterPerSeconSquar (m/s^2, 0.03125, offset -16), forward +
        signal: ESP_Laengsbeschl
        valid: {signal: ESP_QBit_Laengsbeschl, values: [0]}
        invalid: [1022]                     # raw 0x3FE: "not available" (an ABS without ESP sends it; VW)
      accel_y:                              # Unit_ForceOfGravi (g, 0.01, -1.27..1.27) -> m/s^2, left +
        signal: ESP_Querbeschleunigung
        valid: {signal: ESP_QBit_Querb, values: [0]}
  LWI_01:                                   # 0x86, steering angle sensor (J500); DataIDList [0x86] * 16 (opendbc)
    cycle_s: 0.01                           # 100 Hz: openpilot VW carstate (("LWI_01", 100))
    protection: {kind: vw_mqb, counter: COUNTER, crc: CHECKSUM}
    signals:
      steering_wheel_angle:                 # Unit_DegreOfArc (deg, 0.1, 0..800) magnitude, left positive
        signal: LWI_Lenkradwinkel
        sign: {signal: LWI_VZ_Lenkradwinkel, negative: 1}         # 1 = turned right (negative)
        valid: {signal: LWI_QBit_Lenkradwinkel, values: [0]}
  Motor_20:                                 # 0x121, engine ECU J623; 16-entry DataIDList (opendbc)
    cycle_s: 0.02                           # 50 Hz: opendbc safety volkswagen_mqb.h (MSG_MOTOR_20, 50U)
    protection: {kind: vw_mqb, counter: COUNTER, crc: CHECKSUM}
    signals:
      driver_torque:                        # Unit_PerCent (%, 0.4, 0..101.6) pedal -> Nm at the motor:
        signal: MO_Fahrpedalrohwert_01      #   the TELL EV's 280 Nm at 100 % (above 100 %: held at 280)
        table: [[0, 0], [100, 280]]
        valid: {signal: MO_QBit_Fahrpedalwerte_01, values: [0]}
  ESP_05:                                   # 0x106, ABS/ESP J104; DataIDList [0x07] * 16 (opendbc)
    cycle_s: 0.02                           # 50 Hz: opendbc safety volkswagen_mqb.h (MSG_ESP_05, 50U)
    protection: {kind: vw_mqb, counter: COUNTER, crc: CHECKSUM}
    signals:
      brake_pressure:                       # Unit_Bar (bar, 0.3, offset -30, -30..276.6)
        signal: ESP_Bremsdruck
        valid: {signal: ESP_QBit_Bremsdruck, values: [0]}
      brake_pedal:                          # driver brakes (pressure over ESP's threshold): 1 -> 100 %, 0 -> 0 %
        signal: ESP_Fahrer_bremst
        switch: {raw: 1, value: 100}
        valid: {signal: ESP_QBit_Fahrer_bremst, values: [0]}
  Motor_11:                                 # 0xA7, engine ECU J623: VW names its E2E signals Motor_11_CRC/_BZ
    cycle_s: 0.01                           # 10 ms: ASSUMPTION (no rate in opendbc or openpilot)
    protection: {kind: counter, counter: Motor_11_BZ}   # 0xA7 has no DataIDList in opendbc's table: the car's
    #                                         CRC cannot be computed (opendbc's function without one gives a CRC
    #                                         the car does not send), so the alive counter only; Motor_11_CRC is
    #                                         sent as 0 by the simulator and not checked
    signals:
      motor_torque:                         # Unit_NewtoMeter (Nm, 1, offset -509, -509..509), motor shaft
        signal: MO_Mom_Ist_Summe
        valid: {signal: MO_QBit_Motormomente, values: [0]}
  HIL_Optical_01:                           # add-on 0x6C0, 10 ms (GenMsgCycleTime), E2EDataID 64
    protection: {kind: e2e_profile2, counter: HIL_Optical_01_BZ, crc: HIL_Optical_01_CRC}
    signals:
      optical_vx: HIL_Optical_Vx            # m/s, 0.005
      optical_vy: HIL_Optical_Vy            # m/s, 0.005, left positive
      optical_sideslip: HIL_Optical_Beta    # deg, 0.01 -> rad, counter-clockwise positive
  HIL_GNSS_01:                              # add-on 0x6C1, 100 ms, E2EDataID 48
    protection: {kind: e2e_profile2, counter: HIL_GNSS_01_BZ, crc: HIL_GNSS_01_CRC}
    signals:
      gps_latitude: HIL_GNSS_Latitude       # deg, 1e-7, north positive
      gps_fix: HIL_GNSS_Fix                 # 0 no fix .. 5 RTK fixed (VAL_)
  HIL_GNSS_02:                              # add-on 0x6C2, 100 ms, E2EDataID 49
    protection: {kind: e2e_profile2, counter: HIL_GNSS_02_BZ, crc: HIL_GNSS_02_CRC}
    signals:
      gps_longitude: HIL_GNSS_Longitude     # deg, 1e-7, east positive
  HIL_GNSS_03:                              # add-on 0x6C3, 100 ms, E2EDataID 50
    protection: {kind: e2e_profile2, counter: HIL_GNSS_03_BZ, crc: HIL_GNSS_03_CRC}
    signals:
      gps_speed: HIL_GNSS_Speed             # m/s, 0.01, over ground
      gps_heading: HIL_GNSS_Heading         # deg, 0.01, clockwise from north
  HIL_Motor_01:                             # add-on 0x6C4, 10 ms, E2EDataID 96
    protection: {kind: e2e_profile2, counter: HIL_Motor_01_BZ, crc: HIL_Motor_01_CRC}
    signals:
      motor_fallback: HIL_Motor_Fallback    # 1 = the motor follows the driver, not the runtime
      motor_speed: HIL_Motor_Speed          # rpm, 1, signed, at the motor shaft (Motor_12's MO_Drehzahl_01 is
      #                                       unsigned engine speed: no reverse, hence the add-on)
  HIL_Brake_01:                             # add-on 0x6C5, 20 ms, E2EDataID 97
    protection: {kind: e2e_profile2, counter: HIL_Brake_01_BZ, crc: HIL_Brake_01_CRC}
    signals:
      brake_fallback: HIL_Brake_Fallback    # 1 = the brakes follow the driver, not the runtime
  HIL_V2X_01:                               # add-on 0x6C6: event frame (GenMsgSendType Event, no timeout);
    #                                         CAN FD 16 bytes, AUTOSAR SecOC, E2EDataID 112 (key: $HIL_V2X_KEY)
    protection: {kind: secoc, freshness: HIL_V2X_FreshnessValue, mac: HIL_V2X_Authenticator}
    signals:
      v2x_patch_id: HIL_V2X_PatchId         # a known id replaces the patch
      v2x_start: HIL_V2X_StartDistance      # m, 0.1, along the path
      v2x_length: HIL_V2X_PatchLength       # m, 0.1 (0 removes the patch)
      v2x_mu: HIL_V2X_Mu                    # friction coefficient, 0.01

outputs:
  HIL_TorqueReq_01:                         # add-on 0x6D0, 10 ms, E2EDataID 128
    protection: {kind: e2e_profile2, counter: HIL_TorqueReq_01_BZ, crc: HIL_TorqueReq_01_CRC}
    signals:
      torque_request_active: HIL_TorqueReq_Active   # 1 = the controller modified the driver's request
      torque_request: HIL_TorqueReq                 # Nm, 0.1, motor shaft
  HIL_BrakeReq_01:                          # add-on 0x6D1, 10 ms, E2EDataID 129
    protection: {kind: e2e_profile2, counter: HIL_BrakeReq_01_BZ, crc: HIL_BrakeReq_01_CRC}
    signals:
      brake_request_active: HIL_BrakeReq_Active     # 1 = a pressure is requested
      brake_request: HIL_BrakeReq_Pressure          # bar, 0.01, master cylinder
  HIL_Status_01:                            # add-on 0x6D2, 100 ms, E2EDataID 176: RUNTIME_STATUS's signals
    protection: {kind: e2e_profile2, counter: HIL_Status_01_BZ, crc: HIL_Status_01_CRC}
    signals:
      mode: HIL_Mode                        # safety tier (VAL_: INIT .. LIMP)
      solver_time: HIL_SolverTime           # us, saturating (0 in lockstep)
      solver_status: HIL_SolverStatus       # nmpc SOLVER_* code
      controller_id: HIL_ControllerId       # registry id (15 = unknown)
      fault_rx_timeout: HIL_FaultRxTimeout  # fault flags: 1 bit each
      fault_rx_e2e: HIL_FaultRxE2E
      fault_bad_value: HIL_FaultBadValue
      fault_solver: HIL_FaultSolver
      fault_overrun: HIL_FaultOverrun
      fault_bus_error: HIL_FaultBusError
      fault_lockstep: HIL_FaultLockstep
      fault_config: HIL_FaultConfig
      overrun_count: HIL_OverrunCount       # saturating, 12 bit
      fault_vehicle_fallback: HIL_FaultVehicleFallback
      fault_controller: HIL_FaultController
