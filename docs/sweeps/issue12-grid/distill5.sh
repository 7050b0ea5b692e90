#!/bin/bash
# distill5.sh PRESET TARGET NAME DATA: round 5, round-3 data (expert + dwa_lidar) + the vilam rollouts of DATA (B or C)
cd /work/main
D=runs/sample-student
VAL='[scenario1-trial208,scenario2-trial208,scenario3-trial208,scenario4-trial208,scenario1-trial209,scenario2-trial209,scenario3-trial209,scenario4-trial209]'
p=$1; t=$2; n=$3; x=$4
extra="runs/dagger/roll-200/recordings/*.bag"
[ "$x" = C ] && extra="$extra runs/dagger/roll-210/recordings/*.bag"
O=runs/dagger/$n
rm -rf $O
date -u +"start %T"
.venv/bin/vilam-viz distill --config configs/models/vilam_$p.yaml --no-resume --no-merged \
  --teacher recordings/models/sample_teacher --annotations runs/dagger/annotations-$t-$x.jsonl $D/recordings/*.bag $D/recordings-dwa/*.bag $extra \
  --set "distill.val_recordings=$VAL" --out $O/run --export $O/export
echo "rc=$? $(date -u +%T)"
