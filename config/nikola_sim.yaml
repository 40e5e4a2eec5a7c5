# Parameters of the virtual Nikola face (face_retarget.core.sim), kept beside the robot
# description it fits. Weights are in "drive" units: a blendshape's value is its resting
# read-out pushed toward 1 (or 0) by tanh(total drive), so drives above ~1.5 saturate.
# Left and right are deliberately unequal (the real skin and valves are not symmetric).
robot: nikola
noise_std: 0.01          # camera noise on every read, like ARKit's frame-to-frame jitter

# The robot's resting read-out (ARKit sees a non-neutral face at rest); unlisted shapes read 0.
default_readout:
  eyeBlinkLeft: 0.14
  eyeBlinkRight: 0.10
  eyeLookDownLeft: 0.22
  eyeLookDownRight: 0.25
  eyeSquintLeft: 0.06
  eyeSquintRight: 0.08
  jawOpen: 0.04
  mouthClose: 0.07
  mouthFrownLeft: 0.10
  mouthFrownRight: 0.13
  mouthShrugLower: 0.15
  mouthRollLower: 0.05
  mouthPressLeft: 0.06
  mouthPressRight: 0.05
  browInnerUp: 0.08
  browDownRight: 0.03
  cheekSquintLeft: 0.04
  cheekSquintRight: 0.05

# Per actuator: dead_zone is the fraction of the rest->max span with no effect (a pneumatic
# valve that has not opened yet: zero gradient there); curvature k shapes the saturating
# response (1 - exp(-k s)) / (1 - exp(-k)); effects are drives at full command;
# effects_below_rest for bidirectional actuators whose rest lies inside the range.
# tongue_out and neck_pitch have no effect ARKit can see (the paper's tongue).
actuators:
  brow_inner_raise_l: {dead_zone: 0.25, curvature: 2.5, effects: {browInnerUp: 0.55, browOuterUpLeft: 0.25}}
  brow_inner_raise_r: {dead_zone: 0.30, curvature: 2.0, effects: {browInnerUp: 0.45, browOuterUpRight: 0.20}}
  brow_outer_raise_l: {dead_zone: 0.10, curvature: 1.5, effects: {browOuterUpLeft: 1.10, browInnerUp: 0.10}}
  brow_outer_raise_r: {dead_zone: 0.15, curvature: 1.8, effects: {browOuterUpRight: 0.90, browInnerUp: 0.12}}
  brow_lower_l: {dead_zone: 0.20, curvature: 2.0, effects: {browDownLeft: 1.20, browInnerUp: -0.60, eyeSquintLeft: 0.20, noseSneerLeft: 0.10}}
  brow_lower_r: {dead_zone: 0.20, curvature: 2.4, effects: {browDownRight: 1.00, browInnerUp: -0.50, eyeSquintRight: 0.25, noseSneerRight: 0.10}}
  upper_lid_open_l: {dead_zone: 0.15, curvature: 3.0, effects: {eyeWideLeft: 1.20, eyeBlinkLeft: -2.00, eyeLookDownLeft: -0.80, eyeLookUpLeft: 0.20}}
  upper_lid_open_r: {dead_zone: 0.20, curvature: 3.0, effects: {eyeWideRight: 1.00, eyeBlinkRight: -2.00, eyeLookDownRight: -0.70, eyeLookUpRight: 0.25}}
  upper_lid_close_l: {dead_zone: 0.10, curvature: 1.2, effects: {eyeBlinkLeft: 2.20, eyeSquintLeft: 0.30, eyeLookDownLeft: 0.40}}
  upper_lid_close_r: {dead_zone: 0.05, curvature: 1.0, effects: {eyeBlinkRight: 1.90, eyeSquintRight: 0.35, eyeLookDownRight: 0.35}}
  lower_lid_raise_l: {dead_zone: 0.00, curvature: 2.0, effects: {eyeSquintLeft: 0.90, cheekSquintLeft: 0.30, eyeBlinkLeft: 0.25}}
  lower_lid_raise_r: {dead_zone: 0.05, curvature: 2.0, effects: {eyeSquintRight: 0.80, cheekSquintRight: 0.35, eyeBlinkRight: 0.20}}
  cheek_raise_l: {dead_zone: 0.00, curvature: 1.5, effects: {cheekSquintLeft: 1.00, mouthSmileLeft: 0.30, eyeSquintLeft: 0.30, mouthUpperUpLeft: 0.15}}
  cheek_raise_r: {dead_zone: 0.10, curvature: 1.5, effects: {cheekSquintRight: 0.85, mouthSmileRight: 0.25, eyeSquintRight: 0.35, mouthUpperUpRight: 0.10}}
  nose_wrinkle_l: {dead_zone: 0.20, curvature: 2.0, effects: {noseSneerLeft: 1.10, mouthUpperUpLeft: 0.35, browDownLeft: 0.15, cheekSquintLeft: 0.15}}
  nose_wrinkle_r: {dead_zone: 0.15, curvature: 2.0, effects: {noseSneerRight: 0.95, mouthUpperUpRight: 0.30, browDownRight: 0.20, cheekSquintRight: 0.10}}
  lip_corner_pull_l: {dead_zone: 0.10, curvature: 2.0, effects: {mouthSmileLeft: 1.40, mouthDimpleLeft: 0.35, cheekSquintLeft: 0.25, mouthFrownLeft: -0.80, mouthLeft: 0.10}}
  lip_corner_pull_r: {dead_zone: 0.15, curvature: 2.5, effects: {mouthSmileRight: 1.20, mouthDimpleRight: 0.30, cheekSquintRight: 0.25, mouthFrownRight: -0.80, mouthRight: 0.12}}
  lip_corner_depress_l: {dead_zone: 0.00, curvature: 1.5, effects: {mouthFrownLeft: 1.10, mouthStretchLeft: 0.25, mouthSmileLeft: -0.50, mouthShrugLower: 0.20}}
  lip_corner_depress_r: {dead_zone: 0.05, curvature: 1.5, effects: {mouthFrownRight: 1.00, mouthStretchRight: 0.30, mouthSmileRight: -0.50, mouthShrugLower: 0.15}}
  upper_lip_raise_l: {dead_zone: 0.10, curvature: 1.8, effects: {mouthUpperUpLeft: 1.00, noseSneerLeft: 0.25, mouthShrugUpper: 0.20}}
  upper_lip_raise_r: {dead_zone: 0.10, curvature: 1.5, effects: {mouthUpperUpRight: 0.90, noseSneerRight: 0.20, mouthShrugUpper: 0.20}}
  lower_lip_depress_l: {dead_zone: 0.05, curvature: 1.5, effects: {mouthLowerDownLeft: 1.00, mouthRollLower: -0.30, jawOpen: 0.10, mouthShrugLower: -0.40}}
  lower_lip_depress_r: {dead_zone: 0.00, curvature: 1.8, effects: {mouthLowerDownRight: 0.90, mouthRollLower: -0.25, jawOpen: 0.08, mouthShrugLower: -0.40}}
  lip_stretch_l: {dead_zone: 0.10, curvature: 2.0, effects: {mouthStretchLeft: 1.00, mouthDimpleLeft: 0.30, mouthLeft: 0.35, mouthPressLeft: 0.20}}
  lip_stretch_r: {dead_zone: 0.15, curvature: 2.0, effects: {mouthStretchRight: 0.85, mouthDimpleRight: 0.35, mouthRight: 0.40, mouthPressRight: 0.15}}
  lip_pucker: {dead_zone: 0.20, curvature: 1.5, effects: {mouthPucker: 1.30, mouthFunnel: 0.40, mouthSmileLeft: -0.30, mouthSmileRight: -0.30, jawForward: 0.15}}
  lip_press: {dead_zone: 0.00, curvature: 1.2, effects: {mouthPressLeft: 1.00, mouthPressRight: 0.85, mouthRollLower: 0.45, mouthRollUpper: 0.35, mouthClose: 0.30, jawOpen: -0.50}}
  jaw_open: {dead_zone: 0.25, curvature: 1.5, effects: {jawOpen: 1.40, mouthLowerDownLeft: 0.25, mouthLowerDownRight: 0.20, mouthClose: -0.80, mouthFunnel: 0.10, mouthShrugLower: -0.30}}
  eyes_yaw:
    dead_zone: 0.05
    curvature: 1.0
    effects: {eyeLookInLeft: 1.10, eyeLookOutRight: 1.00}          # above rest: looking right
    effects_below_rest: {eyeLookOutLeft: 1.00, eyeLookInRight: 1.15}
  tongue_out: {dead_zone: 0.0, curvature: 1.0, effects: {}}
  neck_pitch: {dead_zone: 0.0, curvature: 1.0, effects: {}}

# Products of two responses: `driver` changes what `actuator` does (an open jaw turns a smile
# into a stretch and a pucker into a funnel; a closing lid with a raised cheek squints more).
interactions:
  - {driver: jaw_open, actuator: lip_corner_pull_l, effects: {mouthSmileLeft: -0.70, mouthStretchLeft: 0.50}}
  - {driver: jaw_open, actuator: lip_corner_pull_r, effects: {mouthSmileRight: -0.60, mouthStretchRight: 0.45}}
  - {driver: jaw_open, actuator: lip_pucker, effects: {mouthPucker: -0.80, mouthFunnel: 1.00}}
  - {driver: jaw_open, actuator: lip_press, effects: {mouthPressLeft: -0.70, mouthPressRight: -0.60, mouthClose: -0.30}}
  - {driver: upper_lid_close_l, actuator: cheek_raise_l, effects: {eyeSquintLeft: 0.50, eyeBlinkLeft: 0.40}}
  - {driver: upper_lid_close_r, actuator: cheek_raise_r, effects: {eyeSquintRight: 0.45, eyeBlinkRight: 0.35}}
  - {driver: brow_lower_l, actuator: nose_wrinkle_l, effects: {noseSneerLeft: 0.40, browDownLeft: 0.20}}

# How the face moves in time (face_retarget.face.dynamics): transport delay and first-order
# time constant in seconds, rate limit in full ranges per second, skin play (hysteresis) as a
# fraction of the range. The paper: "mostly, it takes less than 0.1 seconds to reach the
# desired position"; the heavy jaw is slower and rate-limited. `observe` (the settled reading)
# does not depend on any of this; the timed protocol and the virtual_face node do.
dynamics:
  camera_rate: 60              # ARKit's frame rate
  camera_delay_frames: 1       # a frame is delivered one frame after it was captured
  default: {delay: 0.010, time_constant: 0.015}
  actuators:
    upper_lid_open_l: {delay: 0.006, time_constant: 0.008}
    upper_lid_open_r: {delay: 0.006, time_constant: 0.009}
    upper_lid_close_l: {delay: 0.006, time_constant: 0.008}
    upper_lid_close_r: {delay: 0.007, time_constant: 0.008}
    eyes_yaw: {delay: 0.008, time_constant: 0.012}
    lip_pucker: {delay: 0.012, time_constant: 0.028, hysteresis: 0.01}
    lip_press: {delay: 0.012, time_constant: 0.025, hysteresis: 0.01}
    lip_stretch_l: {delay: 0.010, time_constant: 0.020, hysteresis: 0.005}
    lip_stretch_r: {delay: 0.011, time_constant: 0.022, hysteresis: 0.005}
    lower_lip_depress_l: {delay: 0.012, time_constant: 0.022}
    lower_lip_depress_r: {delay: 0.012, time_constant: 0.024}
    jaw_open: {delay: 0.016, time_constant: 0.030, rate_limit: 8.0}
