#!/bin/bash
# eval5.sh NAME ADAPTERS: vilam with student ADAPTERS on training seeds 300-307, scenarios 1-4 (configs/evaluate.yaml)
cd /work/main
.venv/bin/vilam-viz evaluate --scenarios 1,2,3,4 --trials 8 --methods vilam --no-rrd --workers 1 \
  --set first_seed=300 --set models.students.vilam.adapters=$2 --out runs/dagger/eval-$1
echo "rc=$? $(date -u +%T)"
