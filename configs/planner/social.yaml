# The ViLAM planner (paper Sec. "Socially Aware Motion Planner"): J = β1·goal + β2·soc, where soc
# is the max of an attention map along the projected rollout. The same preset serves the teacher
# map ("VANP"), the distilled student ("ViLAM") and the VLM target (online-VLM baseline); the
# LiDAR footprint and braking tests still define V_r when a scan is present.
name: social
weights:
  goal: 1.0
  soc: 0.5
  clearance: 0.0
  velocity: 0.0
social:
  outside_image: clamp
  behind_camera: ignore
