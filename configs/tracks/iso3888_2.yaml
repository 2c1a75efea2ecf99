# ISO 3888-2 obstacle avoidance ("moose test"), geometry per /work/shared/reference/vehicle-models.md s.4.
# Sections [m]: 12 / 13.5 / 11 / 12.5 / 12; lane widths 1.1 w + 0.25, w + 1, max(1.3 w + 0.25, 3).
# X = 0 at the start of section 1; the path starts at X = -approach_length_m (paper: 85 km/h at X = -80 m).
name: iso3888_2
course: iso3888_2
description: "ISO 3888-2 obstacle avoidance, approach from X = -80 m"
step_m: 0.1
iso3888_2:
  vehicle_width_m: null          # null: from the vehicle file (chassis.width_m)
  approach_length_m: 80.0
  exit_length_m: 40.0
  exit_lane_rule: max            # section 5 width: max(1.3 w + 0.25, 3.0) m (= 3.0 m for cars)
  cone_spacing_m: 3.0            # cones at both gate ends and at most 3 m apart
  reference_line: min_curvature  # smoothest line whose car body clears all cones (QP); or lane_centres
  vehicle_length_m: null         # body length for that QP; null: caller's value, else 4.0 m
  body_margin_m: 0.05            # extra body-to-cone clearance in the QP [m]
  wide_gate_margin_m: 0.15       # clearance in sections 3 and 5 (wider lanes) [m]: room for the driver's tracking lag
  peak_curvature_weight: 0.0     # > 0: the QP also minimises this x max|K| (10: peak K 0.045 -> 0.035 1/m,
                                 # V_max of (16) 14.7 -> 16.7 m/s; the TELL stand-in then leaves the course, see docs/results.md)
