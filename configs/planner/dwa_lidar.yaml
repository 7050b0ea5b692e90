# The paper's LiDAR-only DWA baseline (Fox, Burgard and Thrun 1997): no attention map.
# J = goal + clearance + velocity terms; the LiDAR footprint and braking tests define V_r.
name: dwa_lidar
weights:
  goal: 1.0
  soc: 0.0
  clearance: 0.2
  velocity: 0.1
