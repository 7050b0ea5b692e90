#!/bin/bash
# recordings of the training trials 200-207 driven by the dwa_lidar planner (not the expert)
cd /work/main
D=runs/sample-student/recordings-dwa
for s in $1; do for t in 200 201 202 203 204 205 206 207; do
  test -s $D/scenario$s-trial$t-dwa.bag.scenario.yaml || \
  .venv/bin/vilam-viz simulate --scenario $s --seed $t --driver dwa_lidar --out $D/scenario$s-trial$t-dwa.bag || exit 1
done; done
echo "rc=0 $(date -u +%T)"
