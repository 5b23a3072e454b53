# A real mountain slope: 350 m x 500 m of a 10 m DEM near Mount St Helens, Washington,
# with 300 m of relief under a 50 m flight height (relief = 6x the flight height), flown
# with a DJI Phantom 4 Pro at 1.37 cm GSD. Photos follow the terrain (survey.altitude_mode
# defaults to terrain here: the relief exceeds half the grid's height); home sits at the
# foot of the slope. The DEM's east column is nodata. Data: configs/data/ (MIT, see its
# README); the file has no CRS: EPSG:32149 (NAD83 / Washington South, metres) is assumed.
name: mt-st-helens-slope
terrain:
  dem: data/mt_st_helens_landslide_pre_runout_10m.tif
  crs: "EPSG:32149"
  planning_resolution_m: 10.0
roi:
  polygon_lonlat_deg:
    - [-122.2874590, 45.9529749]
    - [-122.2829456, 45.9530462]
    - [-122.2830914, 45.9575436]
    - [-122.2876051, 45.9574723]
camera:
  preset: dji_phantom4_pro
survey:
  gsd_m: 0.0137
  max_gsd_m: 0.0206
  front_overlap: 0.7
  side_overlap: 0.6
  agl_m: [30, 90]
  elevation_deg: [-90, -30]
optimizer: {seed: 1}
vehicle:
  battery_minutes: 25
