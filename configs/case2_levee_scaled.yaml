# The paper's Case 2 scaled down for the reconstruction simulation on a 2-core machine:
# the same synthetic levee cross-section (planner/synthetic.py), camera (Nikon D7100,
# 35 mm), 1 cm GSD and survey limits as configs/case2_levee.yaml, but a 60 m section
# of the embankment instead of ~500 m (ROI 60 m x 130 m: the whole cross-section; 60
# grid images instead of 364).
name: case2-levee-scaled
terrain:
  synthetic: {kind: levee, size_m: [140, 200], resolution_m: 0.25, seed: 7, base_alt_amsl_m: 1690}
  planning_resolution_m: 0.36
roi:
  polygon_lonlat_deg:
    - [-109.5345645, 40.5182151]
    - [-109.5338555, 40.5182151]
    - [-109.5338555, 40.5193849]
    - [-109.5345645, 40.5193849]
camera:
  preset: nikon_d7100
survey:
  gsd_m: 0.01
  max_gsd_m: 0.015
  n_images: auto
  agl_m: [20, 110]
  elevation_deg: [-90, -30]
optimizer: {population: 30, crossover: 0.7, mutation: 0.05, dynamic_alpha: 1.0,
            max_generations: 200, seed: 1}
