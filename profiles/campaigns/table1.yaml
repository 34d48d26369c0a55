# The paper's Table I: end-to-end experiments, target height = stationary range, 5 trials per row, free flights.
name: table1
profile: ../lab.yaml
backend: sim
trials: 5
base_seed: 1000
planner: flickctl
open_table: true
paper_table: table1
cells:
  - {object: disc24, height: 30 cm, range: 30 cm, arm_speed: 0.2 m/s}
  - {object: disc24, height: 40 cm, range: 40 cm, arm_speed: 0.2 m/s}
  - {object: disc24, height: 50 cm, range: 50 cm, arm_speed: 0.2 m/s}
  - {object: disc24, height: 50 cm, range: 50 cm, arm_speed: 0.0 m/s}
  - {object: disc24, height: 50 cm, range: 50 cm, arm_speed: 0.2 m/s}
  - {object: disc24, height: 50 cm, range: 50 cm, arm_speed: 0.5 m/s}
  - {object: disc24, height: 50 cm, range: 50 cm, arm_speed: 1.0 m/s}
