# The ViLAM planner exactly as the paper writes it (Sec. "Socially Aware Motion Planner"):
# J = β1·goal + β2·soc with soc = the MAXIMUM of the attention map along the projected rollout.
# Kept as the paper-following preset and for the side-by-side rows; `social.yaml` is the variant
# chosen on training seeds (see docs/planner.md). The LiDAR footprint and braking tests still
# define V_r when a scan is present.
name: social_paper
weights:
  goal: 1.0
  soc: 0.5
  clearance: 0.0
  velocity: 0.0
social:
  reduce: max
  outside_image: clamp
  behind_camera: ignore
