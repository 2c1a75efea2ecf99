# Tesla Model 3 Long Range Dual Motor (AWD, 2019-2023): a front induction motor and a rear permanent-magnet
# motor, each with its own single-speed gear and open differential, compliant half-shafts. Tesla publishes
# dimensions, masses and top speeds, not motor torques, the front gear ratio or inertias. Tags: [READ] read in a
# file here (opendbc = the opendbc 0.3.1 package in the venv, opendbc/car/tesla/values.py CarSpecs; vm.md =
# /work/shared/reference/vehicle-models.md); [PUBLISHED] a well-known published figure written from memory (no
# internet here: NOT verified against the source); [DERIVED] arithmetic; [ESTIMATED] / assumption: no public value.
name: tesla_model3_awd
description: "Tesla Model 3 Long Range Dual Motor: front ~147 kW induction + rear ~211 kW PM motor, 9.04:1 each, 235/45R18; Pacejka 2006 205/60R15 tyre coefficients"
max_speed_mps: {value: 64.7, source: "[PUBLISHED] top speed 233 km/h (145 mph), Tesla, Long Range"}

drivetrain: {value: awd, source: "[PUBLISHED] Dual Motor: a drive unit on each axle"}   # fwd | rwd | awd: one motor per driven axle
# rear_torque_share omitted: the pedal splits the wheel torque by the motors' capacities,
# 400 x 9.04 / (220 x 9.04 + 400 x 9.04) = 0.645 to the rear (Tesla's own split is not public)

chassis:
  mass_kg: {value: 1974.0, source: "opendbc CarSpecs TESLA_MODEL_3 mass 1899 kg [READ] (curb weight, variant not stated; Tesla US gives ~1844 kg for the Long Range AWD [PUBLISHED]) + 75 kg driver [DERIVED]"}
  yaw_inertia_kgm2: {value: 3665.0, source: "[ESTIMATED] I_z = 0.9 m a b (dynamic index 0.9, passenger cars 0.8-1.0): 0.9 x 1974 x 1.495 x 1.380"}
  cog_to_front_axle_m: {value: 1.495, source: "[DERIVED] wheelbase 2.875 m (opendbc CarSpecs TESLA_MODEL_3 [READ]) x 52 % rear axle load ([ESTIMATED] ~48/52 front/rear with the front motor)"}
  cog_to_rear_axle_m: {value: 1.380, source: "[DERIVED] wheelbase 2.875 m x 48 % front axle load [ESTIMATED]"}
  cog_height_m: {value: 0.48, source: "[ESTIMATED] battery-floor sedan, 1443 mm tall; no public value (TELL's C-segment chassis has 0.558 m)"}
  track_front_m: {value: 1.580, source: "[PUBLISHED] Tesla Model 3 owner's manual dimensions, 18-inch wheels"}
  track_rear_m: {value: 1.580, source: "[PUBLISHED] Tesla Model 3 owner's manual dimensions, 18-inch wheels"}
  width_m: {value: 1.849, source: "[PUBLISHED] body width, mirrors folded, Tesla Model 3 owner's manual"}
  roll_stiffness_front_share: {value: 0.55, source: "assumption: typical passenger car"}

wheel:
  radius_m: {value: 0.324, source: "[DERIVED] 235/45R18 (the 18-inch Aero wheel's tyre [PUBLISHED]): unloaded 0.2286 + 0.235 x 0.45 = 0.334 m, rolling ~0.97 x that"}
  inertia_kgm2: {value: 1.4, source: "[ESTIMATED] 18-inch alloy + 235/45R18 tyre + hub and disc (PVDC's 205/60R15 car: 1.22 kg m^2, vm.md 2.2)"}
  rolling_resistance_coeff: {value: 0.010, source: "assumption: low-rolling-resistance EV tyre on asphalt"}

tyre:   # assumption: no public Magic Formula data for the Model 3's tyre; the TELL EV's Pacejka 2006 205/60R15 set (vm.md 3.3) [READ]
  nominal_load_N: {value: 4000.0, source: "Pacejka 2006 Table A3.1 FNOMIN (vm.md 3.3); this car's static loads are 4.6-5.1 kN"}
  relaxation_length_m: {value: 0.2, source: "assumption: typical passenger-car relaxation length 0.1-0.5 m; one value for long. and lat."}
  pcx1: {value: 1.685, source: "Pacejka 2006 Table A3.1 PCX1 (assumed for this tyre)"}
  pdx1: {value: 1.210, source: "Pacejka 2006 Table A3.1 PDX1 (assumed for this tyre)"}
  pdx2: {value: -0.037, source: "Pacejka 2006 Table A3.1 PDX2 (assumed for this tyre)"}
  pex1: {value: 0.344, source: "Pacejka 2006 Table A3.1 PEX1 (assumed for this tyre)"}
  pkx1: {value: 21.51, source: "Pacejka 2006 Table A3.1 PKX1 (assumed for this tyre)"}
  pkx2: {value: -0.163, source: "Pacejka 2006 Table A3.1 PKX2 (assumed for this tyre)"}
  pkx3: {value: 0.245, source: "Pacejka 2006 Table A3.1 PKX3 (assumed for this tyre)"}
  pcy1: {value: 1.193, source: "Pacejka 2006 Table A3.1 PCY1 (assumed for this tyre)"}
  pdy1: {value: -0.990, source: "Pacejka 2006 Table A3.1 PDY1 (ISO sign; tyre.py uses |.|; assumed for this tyre)"}
  pdy2: {value: 0.145, source: "Pacejka 2006 Table A3.1 PDY2 (assumed for this tyre)"}
  pey1: {value: -1.003, source: "Pacejka 2006 Table A3.1 PEY1 (assumed for this tyre)"}
  pky1: {value: -14.95, source: "Pacejka 2006 Table A3.1 PKY1 (assumed for this tyre)"}
  pky2: {value: 2.130, source: "Pacejka 2006 Table A3.1 PKY2 (assumed for this tyre)"}
  rbx1: {value: 12.35, source: "Pacejka 2006 Table A3.1 RBX1 (assumed for this tyre)"}
  rbx2: {value: -10.77, source: "Pacejka 2006 Table A3.1 RBX2 (assumed for this tyre)"}
  rcx1: {value: 1.092, source: "Pacejka 2006 Table A3.1 RCX1 (assumed for this tyre)"}
  rby1: {value: 6.461, source: "Pacejka 2006 Table A3.1 RBY1 (assumed for this tyre)"}
  rby2: {value: 4.196, source: "Pacejka 2006 Table A3.1 RBY2 (assumed for this tyre)"}
  rcy1: {value: 1.081, source: "Pacejka 2006 Table A3.1 RCY1 (assumed for this tyre)"}

motor:   # the front drive unit (induction machine)
  max_torque_Nm: {value: 220.0, source: "[ESTIMATED] Tesla publishes no motor torque; 220 Nm gives the 147 kW from 6400 rpm (~86 km/h)"}
  max_power_W: {value: 147000.0, source: "[PUBLISHED] front motor ~147 kW of the Long Range Dual Motor (type-approval figure, from memory)"}
  max_speed_rpm: {value: 18000.0, source: "[ESTIMATED] as the rear motor; 233 km/h needs 16700 rpm at 9.04:1 [DERIVED]"}
  min_torque_Nm: {value: -220.0, source: "assumption: regenerative limit symmetric to the drive limit"}
  inertia_kgm2: {value: 0.05, source: "[ESTIMATED] induction-machine rotor, a little heavier than the PM rear one"}
  time_constant_s: {value: 0.02, source: "assumption: vm.md 3.2 suggests tau_pt 10-30 ms"}
  pure_delay_s: {value: 0.05, source: "assumption: default; scenarios set their own powertrain delay"}

driveline:   # the front gear and open differential
  driven_axle: {value: front, source: "[PUBLISHED] front drive unit"}
  gear_ratio: {value: 9.04, source: "[ESTIMATED] taken equal to the rear 9.04:1; no published front ratio found here"}
  differential_inertia_kgm2: {value: 0.05, source: "assumption: carrier + gears at the carrier"}
  halfshaft_stiffness_Nm_per_rad: {value: 7180.0, source: "[DERIVED] vm.md 2.5: pi r^4 G / (2 L), solid shaft r 13 mm (assumed), L 0.5 m, G 80 GPa (estimate, no public value)"}
  halfshaft_damping_Nms_per_rad: {value: 73.1, source: "[DERIVED] damping ratio ~0.3 of the shuffle mode: 0.3*sqrt(2 k J_c), J_c = 0.05*9.04^2+0.05 = 4.14 kg m^2"}

rear_motor:   # the rear drive unit (permanent-magnet machine)
  max_torque_Nm: {value: 400.0, source: "[ESTIMATED] Tesla publishes no motor torque; third-party figures for this rear motor are ~375-420 Nm [PUBLISHED, from memory]"}
  max_power_W: {value: 211000.0, source: "[PUBLISHED] rear motor ~211 kW of the Long Range Dual Motor (type-approval figure, from memory)"}
  max_speed_rpm: {value: 18000.0, source: "[PUBLISHED] ~18000 rpm of the Model 3 rear motor"}
  min_torque_Nm: {value: -400.0, source: "assumption: regenerative limit symmetric to the drive limit"}
  inertia_kgm2: {value: 0.04, source: "[ESTIMATED] rotor of a ~200 kW PM machine (vm.md 3.2: 0.03-0.05 kg m^2 for the Leaf)"}
  time_constant_s: {value: 0.02, source: "assumption: vm.md 3.2 suggests tau_pt 10-30 ms"}
  pure_delay_s: {value: 0.05, source: "assumption: default; scenarios set their own powertrain delay"}

rear_driveline:
  driven_axle: {value: rear, source: "[PUBLISHED] rear drive unit"}
  gear_ratio: {value: 9.04, source: "[PUBLISHED] Model 3 rear drive unit single-speed reduction 9.04:1 (9.036)"}
  differential_inertia_kgm2: {value: 0.05, source: "assumption: carrier + gears at the carrier"}
  halfshaft_stiffness_Nm_per_rad: {value: 7180.0, source: "[DERIVED] as the front: pi r^4 G / (2 L), r 13 mm (assumed), L 0.5 m, G 80 GPa"}
  halfshaft_damping_Nms_per_rad: {value: 65.5, source: "[DERIVED] damping ratio ~0.3 of the shuffle mode: 0.3*sqrt(2 k J_c), J_c = 0.04*9.04^2+0.05 = 3.32 kg m^2"}

brakes:   # sized so that 100 bar gives ~1 g (as tell_ev): total wheel torque m g R = 1974*9.81*0.324 = 6280 Nm at 100 bar
  front_torque_per_bar_Nm: {value: 21.35, source: "[DERIVED] 0.68 front share x 62.80 Nm/bar / 2 wheels (100 bar ~ 1 g; share an assumption a little above the ideal (b+h)/L = 0.65 at 1 g)"}
  rear_torque_per_bar_Nm: {value: 10.05, source: "[DERIVED] 0.32 rear share x 62.80 Nm/bar / 2 wheels (100 bar ~ 1 g)"}
  time_constant_s: {value: 0.05, source: "assumption: hydraulic brake actuator lag"}
  max_pressure_bar: {value: 150.0, source: "assumption"}

aero:
  drag_coefficient: {value: 0.23, source: "[PUBLISHED] Tesla: cd 0.23"}
  frontal_area_m2: {value: 2.22, source: "[PUBLISHED] commonly quoted 2.22 m^2 (third-party)"}
  air_density_kg_per_m3: {value: 1.2, source: "standard air at ~20 C"}

steering:
  ratio: {value: 12.0, source: "opendbc CarSpecs TESLA_MODEL_3 steerRatio 12.0 [READ] (openpilot's effective ratio)"}
  max_road_wheel_angle_deg: {value: 33.0, source: "[DERIVED] turning circle 11.6 m [PUBLISHED]: asin(L / 5.8 m) = 29.7 deg outer wheel, ~36 deg inner, mean ~33"}
