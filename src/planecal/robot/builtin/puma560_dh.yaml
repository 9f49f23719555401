# PUMA 560 in its own base frame (z up along axis 1), standard DH of K. S. Fu, R. C. Gonzalez,
# C. S. G. Lee, "Robotics: Control, Sensing, Vision, and Intelligence", McGraw-Hill 1987,
# PUMA link coordinate parameters (also C. S. G. Lee and M. Ziegler, IEEE J. Robotics and
# Automation 1984): a2 = 431.8, d2 = 149.09, a3 = -20.32, d4 = 433.07, d6 = 56.25 mm. The
# readings are zero in that table's configuration (theta_offset 0), which is the zero of the
# seed paper's Table 1. The tool is the paper's probe: (-12, 0, 119) mm in frame 6, so that
# d6 + 119 = 175.25 mm and a6 = -12 mm as in Table 1. Converted for the plane with normal
# (0, 1, 0) through (0, -740, 0) this gives puma560.yaml (seed Table 1).
# Joint limits: those of puma560.yaml (Corke's limits moved to this zero, widened).
name: PUMA 560
frame: base
convention: standard_dh
joints:
  - {theta_offset: 0, d: 0, a: 0, alpha: -90}
  - {theta_offset: 0, d: 149.09, a: 431.8, alpha: 0}
  - {theta_offset: 0, d: 0, a: -20.32, alpha: 90}
  - {theta_offset: 0, d: 433.07, a: 0, alpha: -90}
  - {theta_offset: 0, d: 0, a: 0, alpha: 90}
  - {theta_offset: 0, d: 56.25, a: 0, alpha: 0}
tool: [-12, 0, 119.0]
joint_limits: [[-250, 70], [135, 405], [-45, 225], [-180, 180], [-180, 180], [-270, 270]]
