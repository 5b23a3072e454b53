# The paper's Case 1 (Martin et al. 2016, §3.1): a ~50 m spillway through a runoff dike
# near Rock Canyon Park, Provo, Utah, surveyed with a Canon A4000 at 1 cm GSD
# (37.3 m above ground for nadir photos: the paper's "40 m grid"). The terrain is
# synthetic (planner/synthetic.py), placed at the paper's site.
name: case1-spillway
terrain:
  synthetic: {kind: spillway, size_m: 120, resolution_m: 0.25, seed: 3, base_alt_amsl_m: 1460}
  planning_resolution_m: 0.6
roi:
  polygon_lonlat_deg:
    - [-111.6300209, 40.2673274]
    - [-111.6291741, 40.2673320]
    - [-111.6291791, 40.2678726]
    - [-111.6300259, 40.2678680]
camera:
  preset: canon_a4000
survey:
  gsd_m: 0.01
  max_gsd_m: 0.015
  n_images: auto
  front_overlap: 0.75
  side_overlap: 0.60
  agl_m: [10, 120]
  elevation_deg: [-90, -30]
optimizer: {population: 30, crossover: 0.7, mutation: 0.05, dynamic_alpha: 1.0,
            max_generations: 200, seed: 1, weights: {coverage: 1.0, functional: 1.0}}
