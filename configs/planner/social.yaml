# The ViLAM planner as used for the table: J = β1·goal + β2·soc, with soc the MEAN of the
# attention map along each candidate's path read out to at least `lookahead_m` (the paper's
# max along the rollout is `social_paper.yaml`). Values chosen on training seeds only
# (docs/planner.md). The same preset serves the teacher map ("VANP"), the distilled student
# ("ViLAM") and the VLM target (online-VLM baseline); the LiDAR footprint and braking tests
# still define V_r when a scan is present.
name: social
weights:
  goal: 1.0
  soc: 1.0
  clearance: 0.0
  velocity: 0.0
social:
  reduce: mean
  lookahead_m: 4.0
  outside_image: clamp
  behind_camera: ignore
