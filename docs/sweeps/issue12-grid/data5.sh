#!/bin/bash
# round 5: annotate the vilam rollouts (scene oracle; people-only oracle for the ablation student), join with round 3's annotations
cd /work/main
D=runs/sample-student
for r in roll-200 roll-210; do
  for m in scene:oracle-scene-v1 people:oracle-gt-v1; do
    t=${m%%:*}; o=${m#*:}
    .venv/bin/vilam-viz annotate runs/dagger/$r/recordings/*.bag --vlm oracle --every 0.25s \
      --set oracle.model=$o --out runs/dagger/annotations-$t-$r.jsonl || exit 1
  done
done
for t in scene people; do
  cat $D/annotations-$t-dagger.jsonl runs/dagger/annotations-$t-roll-200.jsonl > runs/dagger/annotations-$t-B.jsonl
  cat $D/annotations-$t-dagger.jsonl runs/dagger/annotations-$t-roll-200.jsonl runs/dagger/annotations-$t-roll-210.jsonl > runs/dagger/annotations-$t-C.jsonl
  cp $D/annotations-$t-dagger.config.yaml runs/dagger/annotations-$t-B.config.yaml
  cp $D/annotations-$t-dagger.config.yaml runs/dagger/annotations-$t-C.config.yaml
  cmp <(grep -v '^$' runs/dagger/annotations-$t-roll-200.config.yaml) <(grep -v '^$' $D/annotations-$t-dagger.config.yaml) && echo "same annotate config ($t)"
done
echo "rc=0 $(date -u +%T)"
