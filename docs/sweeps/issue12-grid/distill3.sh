#!/bin/bash
# distill3.sh PRESET TARGET NAME S LAMBDA: round 3, expert + dwa_lidar-driven recordings of trials 200-207
cd /work/main
D=runs/sample-student
VAL='[scenario1-trial208,scenario2-trial208,scenario3-trial208,scenario4-trial208,scenario1-trial209,scenario2-trial209,scenario3-trial209,scenario4-trial209]'
p=$1; t=$2; n=$3; s=$4; l=$5
O=runs/grid-sweep/$n
rm -rf $O
date -u +"start %T"
.venv/bin/vilam-viz distill --config configs/models/vilam_$p.yaml --no-resume --no-merged \
  --teacher recordings/models/sample_teacher --annotations $D/annotations-$t-dagger.jsonl $D/recordings/*.bag $D/recordings-dwa/*.bag \
  --set "distill.val_recordings=$VAL" --set student.motion_upscale=$s --set distill.lambda_vlm=$l --out $O/run --export $O/export
echo "rc=$? $(date -u +%T)"
