# The paper's LiDAR-only DWA baseline (Fox, Burgard and Thrun 1997): no attention map.
# J = goal + clearance + velocity terms; the LiDAR footprint and braking tests define V_r.
# Clearance is measured from the robot's footprint and priced like nav2's inflation layer
# (1 at contact, exp(−k·d) out to the inflation radius); values chosen on training seeds
# (docs/planner.md).
name: dwa_lidar
weights:
  goal: 1.0
  soc: 0.0
  clearance: 0.3
  velocity: 0.1
clearance:
  measure: footprint
  inflation_radius_m: 0.5
  cost_scaling: 10.0
  reduce: max
