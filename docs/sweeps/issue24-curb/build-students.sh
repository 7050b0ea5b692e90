#!/bin/bash
# build-students.sh EXPORT: the three v2 sample students by round 7's kept recipe (D1): student A
# (the committed recipe) from the v2 base data, A's closed-loop states on trials 200-207 annotated
# by both oracles (DAgger, one iteration), then the three students from the aggregated data,
# exported to EXPORT/sample_student, sample_student_no_history, sample_student_people_only.
# Needs runs/v2/models/sample_teacher and runs/v2/sample-student (make sample-models-v2 runs it).
set -e
cd "$(dirname "$0")/../../.."
S=docs/sweeps/issue24-curb
E=${1:-recordings/models/v2}
R=runs/v2/round7
test -s $R/A/export/adapters.safetensors || $S/distill.sh A small runs/v2/sample-student/annotations-scene.jsonl ""
test -s $R/roll-A/annotations-people.jsonl || $S/rollouts.sh A $R/A/export
for t in scene people; do
  cat runs/v2/sample-student/annotations-$t.jsonl $R/roll-A/annotations-$t.jsonl > $R/annotations-$t-D1.jsonl
  cp runs/v2/sample-student/annotations-$t.config.yaml $R/annotations-$t-D1.config.yaml
done
ROLL="$R/roll-A/recordings/*.bag"
$S/distill.sh D1 small $R/annotations-scene-D1.jsonl "$ROLL"
$S/distill.sh D1-nohist no_history $R/annotations-scene-D1.jsonl "$ROLL"
$S/distill.sh D1-people small $R/annotations-people-D1.jsonl "$ROLL"
mkdir -p $E
for p in D1:sample_student D1-nohist:sample_student_no_history D1-people:sample_student_people_only; do
  rm -rf $E/${p#*:}; cp -r $R/${p%%:*}/export $E/${p#*:}
done
echo "students in $E"
