# The issue-24 benchmark, layered over configs/evaluate.yaml (`make eval-table EVAL_WORLD=v2`, or
# `vilam-viz evaluate --config configs/evaluate_v2.yaml`): the calibrated v2 worlds
# (configs/scenarios/scenario<N>_v2.yaml) and the sample models rebuilt on them (trials 100-107
# for the teacher, 200-209 for the students, as before; round 7 of docs/distillation.md chose the
# students' recipe on training seeds 300-307). The v1-v4 worlds and models stay the defaults.
world: v2
models:
  teacher:
    checkpoint: recordings/models/v2/sample_teacher
  students:
    vilam: {adapters: recordings/models/v2/sample_student}
    vilam_no_history: {adapters: recordings/models/v2/sample_student_no_history, use_history: false}
    vilam_people_only: {adapters: recordings/models/v2/sample_student_people_only}
rerun:
  candidates_reach_m: 1.0         # display only: slow candidates continued into view
