#!/bin/bash
# distill6.sh NAME SET...: round 6, round-3 data (expert + dwa_lidar), vilam_small with the --set values given
cd /work/main
D=runs/sample-student
VAL='[scenario1-trial208,scenario2-trial208,scenario3-trial208,scenario4-trial208,scenario1-trial209,scenario2-trial209,scenario3-trial209,scenario4-trial209]'
n=$1; shift
sets=(); for s in "$@"; do sets+=(--set "$s"); done
O=runs/dagger/$n
rm -rf $O
date -u +"start %T"
.venv/bin/vilam-viz distill --config configs/models/vilam_small.yaml --no-resume --no-merged \
  --teacher recordings/models/sample_teacher --annotations $D/annotations-scene-dagger.jsonl $D/recordings/*.bag $D/recordings-dwa/*.bag \
  --set "distill.val_recordings=$VAL" "${sets[@]}" --out $O/run --export $O/export
echo "rc=$? $(date -u +%T)"
