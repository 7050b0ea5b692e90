#!/bin/bash
# Candidate B's extra data: trials 200-207 of scenarios 1-4 on the v2 worlds, driven by the expert
# with DART noise (simulate --driver-noise 0.4), annotated by both oracles like the base data.
cd "$(dirname "$0")/../../.."
D=runs/v2/sample-student/recordings-dart
mkdir -p $D
date -u +"start %T"
for s in 1 2 3 4; do for t in 200 201 202 203 204 205 206 207; do
  test -s $D/scenario$s-trial$t-dart.bag.scenario.yaml || \
  .venv/bin/vilam-viz simulate --scenario $s --seed $t --world v2 --driver-noise 0.4 \
    --out $D/scenario$s-trial$t-dart.bag || exit 1
done; done
for o in scene:oracle-scene-v1 people:oracle-gt-v1; do
  .venv/bin/vilam-viz annotate $D/*.bag --vlm oracle --every 0.25s --set oracle.model=${o#*:} \
    --out runs/v2/sample-student/annotations-dart-${o%%:*}.jsonl || exit 1
done
echo "rc=0 $(date -u +%T)"
