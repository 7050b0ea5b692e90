#!/bin/bash
# eval4.sh NAME VELOCITY_WEIGHT: vilam, vanp, vlm_online on training seeds 300-303 with social.yaml's velocity weight
cd /work/main
.venv/bin/vilam-viz evaluate --scenarios 1,2,3,4 --trials 4 --methods vilam,vanp,vlm_online --no-rrd --workers 1 \
  --set first_seed=300 --set methods.planners.social.weights.velocity=$2 --out runs/grid-sweep/$1
echo "rc=$? $(date -u +%T)"
