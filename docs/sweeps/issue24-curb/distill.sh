#!/bin/bash
# distill.sh NAME PRESET ANNOTATIONS "EXTRA RECORDINGS" [--set k=v ...]: `make sample-student`'s
# distill command (configs/models/vilam_PRESET.yaml, held-out trials 208-209) from the v2 teacher on the v2 base data
# (expert + dwa_lidar) plus EXTRA RECORDINGS, toward ANNOTATIONS; into runs/v2/round7/NAME.
cd "$(dirname "$0")/../../.."
D=runs/v2/sample-student
VAL='[scenario1-trial208,scenario2-trial208,scenario3-trial208,scenario4-trial208,scenario1-trial209,scenario2-trial209,scenario3-trial209,scenario4-trial209]'
n=$1; preset=$2; a=$3; x=$4; shift 4
O=runs/v2/round7/$n
rm -rf $O; mkdir -p $O
date -u +"start %T"
.venv/bin/vilam-viz distill --config configs/models/vilam_$preset.yaml --no-resume --no-merged \
  --teacher runs/v2/models/sample_teacher --annotations $a \
  $D/recordings/*.bag $D/recordings-dwa/*.bag $x \
  --set "distill.val_recordings=$VAL" "$@" --out $O/run --export $O/export
echo "rc=$? $(date -u +%T)"
