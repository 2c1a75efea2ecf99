# A 60 km straight for long drives (the replay benchmark's one-hour log).
name: long_straight
course: segments
description: "60 km straight, lane 3.5 m"
step_m: 0.5
lane_width_m: 3.5
start: {x_m: 0.0, y_m: 0.0, heading_deg: 0.0}
segments:
  - {type: straight, length_m: 60000.0, name: straight}
