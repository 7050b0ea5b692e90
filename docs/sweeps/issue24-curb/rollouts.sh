#!/bin/bash
# rollouts.sh NAME ADAPTERS: DAgger data: vilam with student ADAPTERS drives trials 200-207 of
# scenarios 1-4 (v2 worlds), its states recorded (--record-frames), then annotated by both oracles.
cd "$(dirname "$0")/../../.."
O=runs/v2/round7/roll-$1
date -u +"start %T"
.venv/bin/vilam-viz evaluate --world v2 --scenarios 1,2,3,4 --trials 8 --methods vilam --no-rrd \
  --record-frames --workers ${3:-1} --set first_seed=200 \
  --set models.teacher.checkpoint=runs/v2/models/sample_teacher \
  --set models.students.vilam.adapters=$2 --out $O || exit 1
# name each iteration's rollouts apart (annotations and distill key samples by recording name)
for f in $O/recordings/*_vilam.bag; do mv "$f" "${f%.bag}-$1.bag"; done
for o in scene:oracle-scene-v1 people:oracle-gt-v1; do
  .venv/bin/vilam-viz annotate $O/recordings/*.bag --vlm oracle --every 0.25s \
    --set oracle.model=${o#*:} --out $O/annotations-${o%%:*}.jsonl || exit 1
done
echo "rc=0 $(date -u +%T)"
