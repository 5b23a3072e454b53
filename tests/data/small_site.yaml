# A small valid site for the bad-input and fuzz tests (the demo spillway, 2 m cells).
name: bad-input
terrain:
  synthetic: {kind: spillway, size_m: 100, resolution_m: 0.5, seed: 3, base_alt_amsl_m: 1460}
  planning_resolution_m: 2.0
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
  agl_m: [15, 80]
optimizer: {population: 6, max_generations: 2, seed: 1, tsp_time_limit_s: 2}
