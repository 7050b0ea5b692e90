# The ViLAM planner as used for the table: J = β1·goal + β2·soc, where soc is the MEAN of the
# attention map along each candidate's path, read out to at least `lookahead_m`, from a short
# ground memory of the map (`memory_s`: a hazard seen stays marked after it leaves the view or the
# robot-relative frontiers). The paper's soc (the max along the rollout, no memory) is
# `social_paper.yaml`. Every value here was chosen on training seeds only (trials 300-303), see
# docs/planner.md. The same preset serves the teacher map ("VANP"), the distilled student
# ("ViLAM") and the VLM target (online-VLM baseline); the LiDAR footprint and braking tests still
# define V_r when a scan is present.
name: social
weights:
  goal: 1.0
  soc: 1.0
  clearance: 0.0
  velocity: 0.0
social:
  reduce: mean
  lookahead_m: 4.0
  memory_s: 2.0
  outside_image: clamp
  behind_camera: ignore
