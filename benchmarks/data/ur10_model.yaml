# benchmarks shared case
name: "ur10-mdh"
links:
  - {gamma: 0.0, d: 0.0, a: 0.0, alpha: 0.0}
  - {gamma: 0.0, d: 118.0, a: 0.0, alpha: 90.0}
  - {gamma: 180.0, d: 0.0, a: 612.7, alpha: 0.0}
  - {gamma: 0.0, d: 0.0, a: 571.6, alpha: 0.0}
  - {gamma: 0.0, d: 163.9, a: 0.0, alpha: -90.0}
  - {gamma: 0.0, d: 115.7, a: 0.0, alpha: 90.0}
  - {gamma: 180.0, d: 92.2, a: 0.0, alpha: 0.0}
