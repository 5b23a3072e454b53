# The steep gully of mt_st_helens_gully.yaml (Mount St Helens DEM, 10 m, MIT: configs/data/;
# 280 m x 160 m, about 100 m of relief) surveyed at the grid's own image count (n_images:
# auto, 23 photos) instead of 6: the steep-face site of the reconstruction comparison
# (issue 26; benchmarks/stereo_fit.py). The file has no CRS: EPSG:32149 is assumed.
name: mt-st-helens-gully-auto
terrain:
  dem: data/mt_st_helens_landslide_pre_runout_10m.tif
  crs: "EPSG:32149"
  planning_resolution_m: 10.0
roi:
  polygon_lonlat_deg:
    - [-122.2901669, 45.9568918]
    - [-122.2865559, 45.9569489]
    - [-122.2865092, 45.9555098]
    - [-122.2901200, 45.9554527]
camera:
  preset: dji_phantom4_pro
survey:
  gsd_m: 0.03
  max_gsd_m: 0.045
  n_images: auto
  front_overlap: 0.6
  side_overlap: 0.3
  agl_m: [95, 118]
  elevation_deg: [-90, -45]
optimizer: {seed: 1, starts: 1, max_generations: 40}
vehicle:
  battery_minutes: 25
  max_agl_m: 120
