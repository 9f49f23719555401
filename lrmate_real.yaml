name: the real LR Mate (simulated)
frame: base
convention: modified_dh
joints:
  - {name: J1, alpha: 0, a: 0, theta_offset: 0.15, d: 330.3}
  - {name: J2, alpha: -90, a: 50.25, theta_offset: -89.8, d: 0}
  - {name: J3, alpha: 0, a: 330.4, theta_offset: 0.22, d: 0}
  - {name: J4, alpha: -90, a: 35.3, theta_offset: -0.18, d: 335.35}
  - {name: J5, alpha: 90, a: 0.25, theta_offset: 0.25, d: 0.3}
  - {name: J6, alpha: -90, a: 0.2, theta_offset: -0.12, d: 80.35}
tool: [25.3, -0.2, 120.4]
joint_limits: [[-170, 170], [-100, 145], [-70, 140], [-190, 190], [-125, 125], [-360, 360]]
