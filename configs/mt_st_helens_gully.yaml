# A steep gully on the Mount St Helens DEM (10 m, MIT: configs/data/): 280 m x 160 m
# with about 100 m of relief (305-403 m), a valley 30-40 m below its west rim and
# 60-80 m below its east side, surveyed from near the 120 m ceiling (agl_m up to 118 m,
# max_agl_m 120 m) with few photos, so that straight legs between photos on either
# side of a dip rise above max_agl_m: the mission follows the terrain along them with
# pass-through waypoints (tests/test_terrain_legs.py, tests/test_real_steep.py).
# The file has no CRS: EPSG:32149 is assumed (see configs/data/README.md).
name: mt-st-helens-gully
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
  n_images: 6
  front_overlap: 0.6
  side_overlap: 0.3
  agl_m: [95, 118]
  elevation_deg: [-90, -45]
optimizer: {seed: 1, starts: 1, max_generations: 40}
vehicle:
  battery_minutes: 25
  max_agl_m: 120
