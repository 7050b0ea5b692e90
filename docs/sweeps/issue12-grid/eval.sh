#!/bin/bash
# eval.sh NAME: wait for runs/grid-sweep/NAME's distill, then vilam on training seeds 300-303
cd /work/main
n=$1
while ! grep -q '^rc=' runs/grid-sweep/$n.log; do sleep 10; done
grep -q '^rc=0' runs/grid-sweep/$n.log || { echo "distill failed"; exit 1; }
.venv/bin/vilam-viz evaluate --scenarios 1,2,3,4 --trials 4 --methods vilam --no-rrd --workers 1 \
  --set first_seed=300 --set models.students.vilam.adapters=runs/grid-sweep/$n/export \
  --out runs/grid-sweep/$n/eval
echo "rc=$? $(date -u +%T)"
