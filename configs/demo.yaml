# The README's main job: a small spillway (the paper's Case 1 terrain, a 40 m x 34 m ROI),
# planned, flown in the built-in SITL and re-scored in about a minute on 2 cores.
name: demo-spillway
terrain:
  synthetic: {kind: spillway, size_m: 100, resolution_m: 0.25, seed: 3, base_alt_amsl_m: 1460}
  planning_resolution_m: 0.8
roi:
  polygon_lonlat_deg:
    - [-111.6298338, 40.2674456]
    - [-111.6293634, 40.2674481]
    - [-111.6293662, 40.2677544]
    - [-111.6298366, 40.2677519]
camera:
  preset: canon_a4000
survey:
  gsd_m: 0.01
  max_gsd_m: 0.015
  agl_m: [15, 80]
  elevation_deg: [-90, -30]
optimizer: {population: 20, max_generations: 40, seed: 1, tsp_time_limit_s: 10}
vehicle: {autopilot: px4, cruise_speed_m_s: 5, battery_minutes: 20}
