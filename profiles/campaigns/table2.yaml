# The paper's Table II: throw-in-bucket over the 50 cm bar, buckets at 115 and 135 cm, 10 trials per cell.
name: table2
profile: ../lab.yaml
backend: sim
trials: 10
base_seed: 2000
planner: flickctl
paper_table: table2
cells:
  - {object: disc24, bucket: bucket1}
  - {object: disc24, bucket: bucket2}
  - {object: disc35, bucket: bucket1}
  - {object: disc35, bucket: bucket2}
  - {object: thin19, bucket: bucket1}
  - {object: thin19, bucket: bucket2}
  - {object: pcb1, bucket: bucket1}
  - {object: pcb1, bucket: bucket2}
  - {object: pcb2, bucket: bucket1}
  - {object: pcb2, bucket: bucket2}
  - {object: nut27, bucket: bucket1}
  - {object: nut27, bucket: bucket2}
  - {object: carton, bucket: bucket1}
  - {object: carton, bucket: bucket2}
