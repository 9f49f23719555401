# Yaskawa Motoman dual-arm robot (CTU Prague), right arm with the torso joint, in its base
# frame (z up). Nominal standard DH table from the MRC calibration toolbox
# (github.com/ctu-vras/multirobot-calibration, UserData/Robots/Motoman), as listed in
# shared/data/motoman/README.md; Stepanova et al., Robotics and Computer-Integrated
# Manufacturing 73 (2022) 102250. Joints: torso E (q1) and S, L, U, R, B, T (q2..q7).
# Axes L and U are parallel (alpha = 180 on row L). The probe is a ball of about 58 mm
# radius; its centre is the modelled point.
name: Motoman right arm
frame: base
convention: standard_dh
joints:
  - {theta_offset: -90, d: -263.0, a: 0, alpha: 15}     # TT, torso E
  - {theta_offset: 0, d: 1415.9, a: 150, alpha: -90}    # S
  - {theta_offset: -90, d: 0, a: 614, alpha: 180}       # L
  - {theta_offset: 0, d: 0, a: 200, alpha: -90}         # U
  - {theta_offset: 0, d: -640, a: 0, alpha: 90}         # R
  - {theta_offset: -90, d: 0, a: 30, alpha: 90}         # B
  - {theta_offset: 0, d: 200, a: 0, alpha: 0}           # T
tool: [0, 0, 354]
ball_radius: 58
