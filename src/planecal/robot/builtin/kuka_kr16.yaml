# KUKA KR 16 in its base frame. DH table from "KUKA KR16 DH Parameters for Inverse
# Kinematics" (industrialmonitordirect.com/blogs/knowledgebase/kuka-kr16-dh-parameters-for-
# inverse-kinematics). That page labels the table "Craig", but its link matrix is the
# standard one, Rz(theta) Tz(d) Tx(a) Rx(alpha), so it is read here as standard DH. KUKA's
# axes A1, A4 and A6 turn mathematically negative ($AXIS_DIR): joint_signs -1. Axes 2 and 3
# are parallel. The dimensions are the page's; check them against your robot's datasheet.
# The tool is an example probe.
name: KUKA KR 16
frame: base
convention: standard_dh
joints:
  - {theta_offset: 0, d: 675.0, a: 260.0, alpha: -90}
  - {theta_offset: 0, d: 0, a: 680.0, alpha: 0}
  - {theta_offset: 0, d: 0, a: -35.0, alpha: -90}
  - {theta_offset: 0, d: -695.0, a: 0, alpha: 90}
  - {theta_offset: 0, d: 0, a: 0, alpha: -90}
  - {theta_offset: 0, d: -100.0, a: 0, alpha: 180}
tool: [20, 0, 150]
joint_signs: [-1, 1, 1, -1, 1, -1]
