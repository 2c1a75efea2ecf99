# TELL / Multi-Moby EV stand-in: front central motor, single-speed gear, open differential,
# compliant half-shafts (FWD). The real prototype's data are not public (vehicle-models.md 3.2, 7):
# Nissan-Leaf-like powertrain on the CommonRoad vehicle-1 (Ford Escort, FWD) C-segment chassis.
# "vm.md" = /work/shared/reference/vehicle-models.md. Every value says where it came from.
name: tell_awd
description: "TELL EV stand-in: Leaf-like 80 kW front motor, C-segment chassis (CommonRoad vehicle 1), Pacejka 2006 205/60R15 tyres"
max_speed_mps: {value: 41.6, source: "V_veh,max [DERIVED]: motor max speed 10390 rpm / 7.9377 * 0.304 m = 41.7 m/s (~150 km/h, vm.md 3.2 gives ~156 km/h with r0 0.316)"}

drivetrain: {value: awd, source: "TRA paper: front centralized powertrain (vm.md 0) [READ]"}   # fwd | rwd | awd: one motor per driven axle

chassis:
  mass_kg: {value: 1600.0, source: "vm.md 3.2 suggestion: Leaf-mass chassis ~1600 kg with driver (Leaf 1521 kg + 75 kg driver) [DERIVED]"}
  yaw_inertia_kgm2: {value: 2008.0, source: "[DERIVED] CommonRoad vehicle 1 I_z 1538.9 kg m^2 scaled by mass 1600/1225.9 (same geometry)"}
  cog_to_front_axle_m: {value: 0.884, source: "CommonRoad vehicle 1 a (vm.md 3.2) [READ]"}
  cog_to_rear_axle_m: {value: 1.509, source: "CommonRoad vehicle 1 b (vm.md 3.2) [READ]"}
  cog_height_m: {value: 0.558, source: "CommonRoad vehicle 1 h_cg (vm.md 3.2) [READ]"}
  track_front_m: {value: 1.390, source: "CommonRoad vehicle 1 T_f (vm.md 3.2) [READ]"}
  track_rear_m: {value: 1.423, source: "CommonRoad vehicle 1 T_r (vm.md 3.2) [READ]"}
  width_m: {value: 1.674, source: "CommonRoad vehicle 1 w (vm.md 3.2) [READ]"}
  roll_stiffness_front_share: {value: 0.55, source: "assumption: typical FWD passenger car (front anti-roll bar)"}

wheel:
  radius_m: {value: 0.304, source: "[DERIVED] rolling radius ~0.97 x UNLOADED_RADIUS 0.313 m of the Pacejka 205/60R15 set (vm.md 3.3)"}
  inertia_kgm2: {value: 1.22, source: "PVDC vehicle_parameters.m J_w = 1.22 kg m^2 for the 205/60R15 CarMaker car (vm.md 2.2) [READ]"}
  rolling_resistance_coeff: {value: 0.012, source: "assumption: textbook passenger-car tyre on asphalt (0.010-0.015)"}

tyre:   # Pacejka, Tyre and Vehicle Dynamics 2nd ed. (2006) Table A3.1, 205/60R15 91V, 2.2 bar (vm.md 3.3) [READ]
  nominal_load_N: {value: 4000.0, source: "Pacejka 2006 Table A3.1 FNOMIN (vm.md 3.3)"}
  relaxation_length_m: {value: 0.2, source: "assumption: typical passenger-car relaxation length 0.1-0.5 m; one value for long. and lat."}
  pcx1: {value: 1.685, source: "Pacejka 2006 Table A3.1 PCX1"}
  pdx1: {value: 1.210, source: "Pacejka 2006 Table A3.1 PDX1"}
  pdx2: {value: -0.037, source: "Pacejka 2006 Table A3.1 PDX2"}
  pex1: {value: 0.344, source: "Pacejka 2006 Table A3.1 PEX1"}
  pkx1: {value: 21.51, source: "Pacejka 2006 Table A3.1 PKX1"}
  pkx2: {value: -0.163, source: "Pacejka 2006 Table A3.1 PKX2"}
  pkx3: {value: 0.245, source: "Pacejka 2006 Table A3.1 PKX3"}
  pcy1: {value: 1.193, source: "Pacejka 2006 Table A3.1 PCY1"}
  pdy1: {value: -0.990, source: "Pacejka 2006 Table A3.1 PDY1 (ISO sign; tyre.py uses |.|)"}
  pdy2: {value: 0.145, source: "Pacejka 2006 Table A3.1 PDY2"}
  pey1: {value: -1.003, source: "Pacejka 2006 Table A3.1 PEY1"}
  pky1: {value: -14.95, source: "Pacejka 2006 Table A3.1 PKY1"}
  pky2: {value: 2.130, source: "Pacejka 2006 Table A3.1 PKY2"}
  rbx1: {value: 12.35, source: "Pacejka 2006 Table A3.1 RBX1"}
  rbx2: {value: -10.77, source: "Pacejka 2006 Table A3.1 RBX2"}
  rcx1: {value: 1.092, source: "Pacejka 2006 Table A3.1 RCX1"}
  rby1: {value: 6.461, source: "Pacejka 2006 Table A3.1 RBY1"}
  rby2: {value: 4.196, source: "Pacejka 2006 Table A3.1 RBY2"}
  rcy1: {value: 1.081, source: "Pacejka 2006 Table A3.1 RCY1"}

motor:
  max_torque_Nm: {value: 280.0, source: "Nissan Leaf 2011-12, goauto.com.au (vm.md 3.2) [READ]"}
  max_power_W: {value: 80000.0, source: "Nissan Leaf 2011-12, goauto.com.au (vm.md 3.2) [READ]"}
  max_speed_rpm: {value: 10390.0, source: "Nissan Leaf, livingleaf.info (vm.md 3.2) [READ]"}
  min_torque_Nm: {value: -280.0, source: "assumption: regenerative limit symmetric to the drive limit"}
  inertia_kgm2: {value: 0.04, source: "assumption: vm.md 3.2 suggests J_m 0.03-0.05 kg m^2"}
  time_constant_s: {value: 0.02, source: "assumption: vm.md 3.2 suggests tau_pt 10-30 ms"}
  pure_delay_s: {value: 0.05, source: "assumption: default; the paper says real EV delays can exceed 100 ms, scenarios sweep 0-0.15 s"}

driveline:
  driven_axle: {value: front, source: "TRA paper: front centralized powertrain (vm.md 0) [READ]"}
  gear_ratio: {value: 7.9377, source: "Nissan Leaf final drive, livingleaf.info (vm.md 3.2) [READ]"}
  differential_inertia_kgm2: {value: 0.05, source: "assumption: carrier + gears at the carrier"}
  halfshaft_stiffness_Nm_per_rad: {value: 5200.0, source: "[DERIVED] vm.md 2.5: solid shaft r 12 mm, L 0.5 m, G 80 GPa -> 5.2 kNm/rad (estimate, no public value)"}
  halfshaft_damping_Nms_per_rad: {value: 50.0, source: "[DERIVED] damping ratio ~0.3 of the shuffle mode: 0.3*sqrt(2 k J_c), J_c = 0.04*7.9377^2+0.05 = 2.57 kg m^2"}

brakes:   # sized so that 100 bar gives ~1 g: total wheel torque m g R = 1600*9.81*0.304 = 4772 Nm at 100 bar
  front_torque_per_bar_Nm: {value: 20.28, source: "[DERIVED] 0.85 front share x 47.72 Nm/bar / 2 wheels (100 bar ~ 1 g; share is an assumption near the ideal (b+h)/L = 0.86 at 1 g, CommonRoad T_sb is 0.76)"}
  rear_torque_per_bar_Nm: {value: 3.58, source: "[DERIVED] 0.15 rear share x 47.72 Nm/bar / 2 wheels (100 bar ~ 1 g)"}
  time_constant_s: {value: 0.05, source: "assumption: hydraulic brake actuator lag"}
  max_pressure_bar: {value: 150.0, source: "assumption"}

aero:
  drag_coefficient: {value: 0.29, source: "assumption: Nissan-Leaf-like C-segment EV (published cd ~0.28-0.29, not verified here)"}
  frontal_area_m2: {value: 2.3, source: "assumption: C-segment hatchback"}
  air_density_kg_per_m3: {value: 1.2, source: "standard air at ~20 C"}

steering:
  ratio: {value: 16.0, source: "assumption: typical passenger-car steering ratio"}
  max_road_wheel_angle_deg: {value: 35.0, source: "assumption"}

rear_motor:
  max_torque_Nm: {value: 280.0, source: "Nissan Leaf 2011-12, goauto.com.au (vm.md 3.2) [READ]"}
  max_power_W: {value: 80000.0, source: "Nissan Leaf 2011-12, goauto.com.au (vm.md 3.2) [READ]"}
  max_speed_rpm: {value: 10390.0, source: "Nissan Leaf, livingleaf.info (vm.md 3.2) [READ]"}
  min_torque_Nm: {value: -280.0, source: "assumption: regenerative limit symmetric to the drive limit"}
  inertia_kgm2: {value: 0.04, source: "assumption: vm.md 3.2 suggests J_m 0.03-0.05 kg m^2"}
  time_constant_s: {value: 0.02, source: "assumption: vm.md 3.2 suggests tau_pt 10-30 ms"}
  pure_delay_s: {value: 0.05, source: "assumption: default; the paper says real EV delays can exceed 100 ms, scenarios sweep 0-0.15 s"}

rear_driveline:
  driven_axle: {value: rear, source: "TRA paper: front centralized powertrain (vm.md 0) [READ]"}
  gear_ratio: {value: 7.9377, source: "Nissan Leaf final drive, livingleaf.info (vm.md 3.2) [READ]"}
  differential_inertia_kgm2: {value: 0.05, source: "assumption: carrier + gears at the carrier"}
  halfshaft_stiffness_Nm_per_rad: {value: 5200.0, source: "[DERIVED] vm.md 2.5: solid shaft r 12 mm, L 0.5 m, G 80 GPa -> 5.2 kNm/rad (estimate, no public value)"}
  halfshaft_damping_Nms_per_rad: {value: 50.0, source: "[DERIVED] damping ratio ~0.3 of the shuffle mode: 0.3*sqrt(2 k J_c), J_c = 0.04*7.9377^2+0.05 = 2.57 kg m^2"}

