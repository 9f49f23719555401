# Universal Robots UR5 (CB-series) in its base frame, standard DH as published by Universal
# Robots: "DH parameters for calculations of kinematics and dynamics"
# (universal-robots.com/articles/ur/application-installation/dh-parameters-for-calculations-
# of-kinematics-and-dynamics/): d1 = 89.159, a2 = -425, a3 = -392.25, d4 = 109.15,
# d5 = 94.65, d6 = 82.3 mm, alpha1 = alpha4 = 90, alpha5 = -90 deg. Axes 2, 3, 4 are parallel.
# The tool is an example probe 100 mm beyond the flange, 15 mm off the flange axis (so that
# the joint 6 offset is observable, like the seed paper's a6 = -12 mm).
name: UR5
frame: base
convention: standard_dh
joints:
  - {theta_offset: 0, d: 89.159, a: 0, alpha: 90}
  - {theta_offset: 0, d: 0, a: -425.0, alpha: 0}
  - {theta_offset: 0, d: 0, a: -392.25, alpha: 0}
  - {theta_offset: 0, d: 109.15, a: 0, alpha: 90}
  - {theta_offset: 0, d: 94.65, a: 0, alpha: -90}
  - {theta_offset: 0, d: 82.3, a: 0, alpha: 0}
tool: [15, 0, 100]
joint_limits: [[-360, 360], [-360, 360], [-360, 360], [-360, 360], [-360, 360], [-360, 360]]
