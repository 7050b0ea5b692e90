#!/bin/bash
# score.sh NAME ADAPTERS [WORKERS]: the round-7 score: vilam with student ADAPTERS and the v2
# teacher, v2 worlds, scenarios 1-4 x training seeds 300-307 (32 episodes), no .rrd.
cd "$(dirname "$0")/../../.."
date -u +"start %T"
.venv/bin/vilam-viz evaluate --world v2 --scenarios 1,2,3,4 --trials 8 --methods vilam --no-rrd \
  --workers ${3:-1} --set first_seed=300 --set models.teacher.checkpoint=runs/v2/models/sample_teacher \
  --set models.students.vilam.adapters=$2 --out runs/v2/round7/score-$1
echo "rc=$? $(date -u +%T)"
