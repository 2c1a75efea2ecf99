# ZEBRA (Univ. of Surrey): modified Renault Twizy 80, L7e quadricycle, rear central motor,
# single-speed gear, open differential (RWD). "vm.md" = /work/shared/reference/vehicle-models.md 3.1.
# CoG height, axle load split, yaw inertia and tyre data are NOT public: marked as assumptions.
name: zebra_twizy
description: "ZEBRA = Renault Twizy 80, rear 13 kW motor, 9.23:1 single-speed, open differential"
max_speed_mps: {value: 22.22, source: "V_veh,max = Twizy 80 top speed 80 km/h, alvolante.it / automotion.lu (vm.md 3.1) [READ]"}

drivetrain: {value: rwd, source: "TRA paper: rear central motor (vm.md 0) [READ]"}   # fwd | rwd | awd: one motor per driven axle

chassis:
  mass_kg: {value: 549.0, source: "[DERIVED] kerb 474 kg (automovilonline.com.mx, vm.md 3.1 [READ]) + 75 kg driver"}
  yaw_inertia_kgm2: {value: 350.0, source: "assumption: vm.md 3.1 suggests 300-400 kg m^2 (box estimates 276.5 and 430.2 in model files)"}
  cog_to_front_axle_m: {value: 0.961, source: "[DERIVED] wheelbase 1.686 m (vm.md 3.1 [READ]) x assumed 57 % rear axle load (rear motor + battery)"}
  cog_to_rear_axle_m: {value: 0.725, source: "[DERIVED] wheelbase 1.686 m x assumed 43 % front axle load"}
  cog_height_m: {value: 0.47, source: "assumption: vm.md 3.1 suggests 0.45-0.5 m"}
  track_front_m: {value: 1.094, source: "OssianEriksson/autonomous-twizy physical.yaml (vm.md 3.1) [READ]"}
  track_rear_m: {value: 1.080, source: "OssianEriksson/autonomous-twizy physical.yaml (vm.md 3.1) [READ]"}
  width_m: {value: 1.24, source: "press figure 2.34 x 1.24 x 1.45 m, mypaper.sg (vm.md 3.1) [READ]"}
  roll_stiffness_front_share: {value: 0.5, source: "assumption"}

wheel:
  radius_m: {value: 0.28, source: "dynamic radius 0.28 m, TUM Renault_Twizy() parameter file (vm.md 3.1) [READ]; one radius for both axles is an assumption (125/80R13 front, 145/80R13 rear)"}
  inertia_kgm2: {value: 0.5, source: "assumption: 13-inch steel wheel + tyre + hub + disc"}
  rolling_resistance_coeff: {value: 0.0161, source: "TUM Renault_Twizy() f_R (vm.md 3.1) [READ, use with caution]"}

tyre:   # assumption: the Pacejka 2006 205/60R15 set (vm.md 3.3) is used for the Twizy too (no Twizy MF data public)
  nominal_load_N: {value: 4000.0, source: "Pacejka 2006 Table A3.1 FNOMIN (same set as TELL, assumption)"}
  relaxation_length_m: {value: 0.2, source: "assumption: typical relaxation length; one value for long. and lat."}
  pcx1: {value: 1.685, source: "Pacejka 2006 Table A3.1 PCX1 (assumed for the Twizy)"}
  pdx1: {value: 1.210, source: "Pacejka 2006 Table A3.1 PDX1 (assumed for the Twizy)"}
  pdx2: {value: -0.037, source: "Pacejka 2006 Table A3.1 PDX2 (assumed for the Twizy)"}
  pex1: {value: 0.344, source: "Pacejka 2006 Table A3.1 PEX1 (assumed for the Twizy)"}
  pkx1: {value: 21.51, source: "Pacejka 2006 Table A3.1 PKX1 (assumed for the Twizy)"}
  pkx2: {value: -0.163, source: "Pacejka 2006 Table A3.1 PKX2 (assumed for the Twizy)"}
  pkx3: {value: 0.245, source: "Pacejka 2006 Table A3.1 PKX3 (assumed for the Twizy)"}
  pcy1: {value: 1.193, source: "Pacejka 2006 Table A3.1 PCY1 (assumed for the Twizy)"}
  pdy1: {value: -0.990, source: "Pacejka 2006 Table A3.1 PDY1 (assumed for the Twizy)"}
  pdy2: {value: 0.145, source: "Pacejka 2006 Table A3.1 PDY2 (assumed for the Twizy)"}
  pey1: {value: -1.003, source: "Pacejka 2006 Table A3.1 PEY1 (assumed for the Twizy)"}
  pky1: {value: -14.95, source: "Pacejka 2006 Table A3.1 PKY1 (assumed for the Twizy)"}
  pky2: {value: 2.130, source: "Pacejka 2006 Table A3.1 PKY2 (assumed for the Twizy)"}
  rbx1: {value: 12.35, source: "Pacejka 2006 Table A3.1 RBX1 (assumed for the Twizy)"}
  rbx2: {value: -10.77, source: "Pacejka 2006 Table A3.1 RBX2 (assumed for the Twizy)"}
  rcx1: {value: 1.092, source: "Pacejka 2006 Table A3.1 RCX1 (assumed for the Twizy)"}
  rby1: {value: 6.461, source: "Pacejka 2006 Table A3.1 RBY1 (assumed for the Twizy)"}
  rby2: {value: 4.196, source: "Pacejka 2006 Table A3.1 RBY2 (assumed for the Twizy)"}
  rcy1: {value: 1.081, source: "Pacejka 2006 Table A3.1 RCY1 (assumed for the Twizy)"}

motor:
  max_torque_Nm: {value: 57.0, source: "enop.vn 'Powertrain of Twizy'; carplusmotor (vm.md 3.1) [READ]"}
  max_power_W: {value: 13000.0, source: "13 kW, leht.postimees.ee (vm.md 3.1) [READ]; enop.vn says 12 kW"}
  max_speed_rpm: {value: 7500.0, source: "enop.vn (vm.md 3.1) [READ]"}
  min_torque_Nm: {value: -57.0, source: "assumption: regenerative limit symmetric to the drive limit"}
  inertia_kgm2: {value: 0.012, source: "assumption: small 13 kW induction machine rotor"}
  time_constant_s: {value: 0.02, source: "assumption: tau_pt 10-30 ms (vm.md 3.2 range)"}
  pure_delay_s: {value: 0.05, source: "assumption: measured Twizy delay not public (vm.md 7)"}

driveline:
  driven_axle: {value: rear, source: "TRA paper: rear central motor (vm.md 0) [READ]"}
  gear_ratio: {value: 9.23, source: "enop.vn (vm.md 3.1) [READ]; 7500 rpm / 9.23 x 0.28 m = 86 km/h consistent with 80 km/h top speed"}
  differential_inertia_kgm2: {value: 0.02, source: "assumption"}
  halfshaft_stiffness_Nm_per_rad: {value: 3140.0, source: "[DERIVED] vm.md 2.5 formula pi r^4 G / (2 L) with assumed r 10 mm, L 0.4 m, G 80 GPa"}
  halfshaft_damping_Nms_per_rad: {value: 24.0, source: "[DERIVED] damping ratio ~0.3 of the shuffle mode: 0.3*sqrt(2 k J_c), J_c = 0.012*9.23^2+0.02 = 1.04 kg m^2"}

brakes:   # sized so that 100 bar gives ~1 g: total wheel torque m g R = 549*9.81*0.28 = 1508 Nm at 100 bar
  front_torque_per_bar_Nm: {value: 5.28, source: "[DERIVED] 0.70 front share (assumption, ~ideal at 1 g: (b+h)/L = 0.71) x 15.08 Nm/bar / 2 wheels (100 bar ~ 1 g)"}
  rear_torque_per_bar_Nm: {value: 2.26, source: "[DERIVED] 0.30 rear share x 15.08 Nm/bar / 2 wheels (100 bar ~ 1 g)"}
  time_constant_s: {value: 0.05, source: "assumption: hydraulic brake actuator lag"}
  max_pressure_bar: {value: 150.0, source: "assumption"}

aero:
  drag_coefficient: {value: 0.37, source: "TUM Renault_Twizy() c_W (vm.md 3.1) [READ, use with caution]"}
  frontal_area_m2: {value: 2.0, source: "TUM Renault_Twizy() A (vm.md 3.1) [READ, use with caution]"}
  air_density_kg_per_m3: {value: 1.2, source: "standard air at ~20 C"}

steering:
  ratio: {value: 15.0, source: "assumption"}
  max_road_wheel_angle_deg: {value: 35.0, source: "assumption"}
