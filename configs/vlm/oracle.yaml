# Ground-truth frontier ORACLE: a stand-in for the VLM on synthetic recordings. It is not a VLM:
# it reads the simulator's ground truth (/vilam/ground_truth) and predicts people at constant
# velocity. Its annotations are recorded with model "oracle-gt-v1" and source "oracle".
backend: oracle
every_s: 0.25
frontiers:
  near: 1.5          # m ahead of the robot origin (the D435i on a Husky sees the ground from ~1.4 m)
  far: 5.0
  center_width: 1.2  # Husky width 0.67 m plus a margin each side
  side_width: 2.0
  horizon_s: 3.0
map:
  sigma_frac: 0.03
oracle:
  model: oracle-gt-v1
  dt_s: 0.1
  margin: 0.3
  discount_at_horizon: 0.5
