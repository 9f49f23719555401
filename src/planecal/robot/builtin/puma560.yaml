# PUMA 560 in identification form: seed paper (Ikits & Hollerbach) Table 1.
# Row 0 is the base row: plane frame -1 to frame 0 (axis 1 parallel to the plane, 740 mm away).
# Lengths in mm, angles in degrees. A missing key means 0; convention defaults to dh.
name: PUMA 560
links:
  - {gamma: 0, d: 740.0, a: 0, alpha: 90}
  - {gamma: 0, d: 0, a: 0, alpha: -90}
  - {gamma: 0, a: 431.8, alpha: 0, beta: 0, convention: hayati}
  - {gamma: 0, d: 149.09, a: -20.32, alpha: 90}
  - {gamma: 0, d: 433.07, a: 0, alpha: -90}
  - {gamma: 0, d: 0, a: 0, alpha: 90}
  - {gamma: 0, d: 175.25, a: -12.0, alpha: 0}
# Joint limits: Corke's (Paul's signs: J1 +-160, J2 -45..225, J3 -225..45, J4 -110..170,
# J5 +-100, J6 +-266 deg) converted to Table 1 zeros, theta_TableI = q_Corke + (90, 180, 180,
# 0, 0, 0) deg (checked numerically in tests/test_simulate.py; see simulate.py). The joint-1
# offset is a choice of where the robot stands: +90 makes it face the plane. J4 is widened to
# +-180 because the wrist flip (q4 + 180, -q5, q6 + 180) fits the same links.
joint_limits: [[-70, 250], [135, 405], [-45, 225], [-180, 180], [-100, 100], [-270, 270]]
