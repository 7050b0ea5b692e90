# `vilam-viz demo` (what `make demo` runs): the embedded default, all of it synthetic or a stand-in.
#   recording: recordings/sample/scenario2_seed0.bag (the project's simulator; the "human" is its
#              expert driver)
#   teacher:   the project's small VANP (configs/models/vanp_small.yaml) pretrained on synthetic
#              scenarios (make sample-teacher) - not VANP's published weights (there are none)
#   VLM:       the scene-aware ground-truth ORACLE oracle-scene-v1 (people, curbs, obstacles, dead
#              ends, judged from what the camera sees) - a stand-in, not a VLM
#   students:  ViLAM distilled from that teacher toward that oracle (make sample-student), and its
#              ablation without image history; replay logs the attention probe of every map
# Layered over the ReplayConfig defaults (as configs/replay.yaml is); --config/--set go on top.
name: demo
models:
  teacher:
    checkpoint: recordings/models/sample_teacher
  students:
    vilam: {adapters: recordings/models/sample_student}
    vilam_no_history: {adapters: recordings/models/sample_student_no_history, use_history: false}
vlm:
  source: oracle
  oracle: {model: oracle-scene-v1}  # the scene-aware oracle the sample students were distilled toward
run_variants: [full, no_history]
rerun:
  # two variants each log the camera image: re-encode it at 3/4 size to keep the file small
  image: jpeg
  image_scale: 0.75
  jpeg_quality: 65
