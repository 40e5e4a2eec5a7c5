# A copy of config/nikola.yaml with no *_sim.yaml beside it: `--face sim --face-seed N` then
# builds a random virtual face (core.sim.random_sim_parameters), not the tuned Nikola one.
# Nikola-like robot face: 32 pneumatic face actuators, commands 0..255.
# The one source of truth for this face: every tool takes --robot PATH to use another.
name: nikola
actuators:                       # order = command vector order
  - {name: brow_inner_raise_l, min: 0, max: 255, rest: 0}
  - {name: brow_inner_raise_r, min: 0, max: 255, rest: 0}
  - {name: brow_outer_raise_l, min: 0, max: 255, rest: 0}
  - {name: brow_outer_raise_r, min: 0, max: 255, rest: 0}
  - {name: brow_lower_l, min: 0, max: 255, rest: 0}
  - {name: brow_lower_r, min: 0, max: 255, rest: 0}
  - {name: upper_lid_open_l, min: 0, max: 255, rest: 0}
  - {name: upper_lid_open_r, min: 0, max: 255, rest: 0}
  - {name: upper_lid_close_l, min: 0, max: 255, rest: 0}
  - {name: upper_lid_close_r, min: 0, max: 255, rest: 0}
  - {name: lower_lid_raise_l, min: 0, max: 255, rest: 0}
  - {name: lower_lid_raise_r, min: 0, max: 255, rest: 0}
  - {name: cheek_raise_l, min: 0, max: 255, rest: 0}
  - {name: cheek_raise_r, min: 0, max: 255, rest: 0}
  - {name: nose_wrinkle_l, min: 0, max: 255, rest: 0}
  - {name: nose_wrinkle_r, min: 0, max: 255, rest: 0}
  - {name: lip_corner_pull_l, min: 0, max: 255, rest: 0}
  - {name: lip_corner_pull_r, min: 0, max: 255, rest: 0}
  - {name: lip_corner_depress_l, min: 0, max: 255, rest: 0}
  - {name: lip_corner_depress_r, min: 0, max: 255, rest: 0}
  - {name: upper_lip_raise_l, min: 0, max: 255, rest: 0}
  - {name: upper_lip_raise_r, min: 0, max: 255, rest: 0}
  - {name: lower_lip_depress_l, min: 0, max: 255, rest: 0}
  - {name: lower_lip_depress_r, min: 0, max: 255, rest: 0}
  - {name: lip_stretch_l, min: 0, max: 255, rest: 0}
  - {name: lip_stretch_r, min: 0, max: 255, rest: 0}
  - {name: lip_pucker, min: 0, max: 255, rest: 0}
  - {name: lip_press, min: 0, max: 255, rest: 0}
  - {name: jaw_open, min: 0, max: 255, rest: 0}
  - {name: eyes_yaw, min: 0, max: 255, rest: 128}
  - {name: tongue_out, min: 0, max: 255, rest: 0}
  - {name: neck_pitch, min: 0, max: 255, rest: 0}
antagonistic_pairs:              # never both active: it would tear the skin
  - [brow_inner_raise_l, brow_lower_l]
  - [upper_lid_open_l, upper_lid_close_l]
  - [lip_corner_pull_l, lip_corner_depress_l]
  - [brow_inner_raise_r, brow_lower_r]
  - [upper_lid_open_r, upper_lid_close_r]
  - [lip_corner_pull_r, lip_corner_depress_r]
  - [lip_pucker, lip_stretch_l]
  - [lip_pucker, lip_stretch_r]
blendshapes: arkit               # judged on all 52 ARKit blendshapes
settle_time: 1.0                 # seconds to wait after a command before reading the face
