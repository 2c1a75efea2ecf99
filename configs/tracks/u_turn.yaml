# U-turn of the paper's Fig. 6 (ZEBRA experiment): straight entry, 10 m radius semicircle, straight exit.
# Entry 28.5 m: the semicircle (pi * 10 = 31.4 m) then ends at s = 59.9 m, matching the paper
# ("the semi-circular trajectory section ends at s = ~60 m"); braking onset s ~ 14 m is then
# ~14.5 m before the arc. Lane width is not given by the paper (assumed 3.5 m).
name: u_turn
course: segments
description: "U-turn, entry 28.5 m, R = 10 m left semicircle, exit 30 m, lane 3.5 m"
step_m: 0.1
lane_width_m: 3.5
start: {x_m: 0.0, y_m: 0.0, heading_deg: 0.0}
segments:
  - {type: straight, length_m: 28.5, name: entry}
  - {type: arc, radius_m: 10.0, angle_deg: 180.0, name: arc}
  - {type: straight, length_m: 30.0, name: exit}
