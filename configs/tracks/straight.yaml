# Straight lane for the traction (launch, mu-step) scenarios.
name: straight
course: segments
description: "200 m straight, lane 3.5 m"
step_m: 0.1
lane_width_m: 3.5
start: {x_m: 0.0, y_m: 0.0, heading_deg: 0.0}
segments:
  - {type: straight, length_m: 200.0, name: straight}
