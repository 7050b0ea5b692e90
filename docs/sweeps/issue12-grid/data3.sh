#!/bin/bash
# wait for the dwa recordings, annotate them (scene oracle), join with the expert annotations
cd /work/main
D=runs/sample-student
while [ "$(grep -c '^rc=0' runs/grid-sweep/dd12.log runs/grid-sweep/dd34.log | awk -F: '{s+=$2} END {print s}')" != 2 ]; do sleep 5; done
.venv/bin/vilam-viz annotate $D/recordings-dwa/*.bag --vlm oracle --every 0.25s \
  --set oracle.model=oracle-scene-v1 --out $D/annotations-scene-dwa.jsonl || exit 1
cat $D/annotations-scene.jsonl $D/annotations-scene-dwa.jsonl > $D/annotations-scene-dagger.jsonl
cp $D/annotations-scene.config.yaml $D/annotations-scene-dagger.config.yaml
cmp <(grep -v '^$' $D/annotations-scene-dwa.config.yaml) <(grep -v '^$' $D/annotations-scene.config.yaml) && echo "same annotate config"
echo "rc=0 $(date -u +%T)"
