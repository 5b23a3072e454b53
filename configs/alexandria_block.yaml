# A real DEM: a 200 m x 200 m city block of Alexandria, Virginia, from a 2 m LiDAR DSM
# (buildings up to ~50 m, trees), flown with a DJI Phantom 4 Pro at 2.5 cm GSD.
# Data: configs/data/ (MIT, see its README). Occlusion by buildings matters here.
name: alexandria-block
terrain:
  dem: data/alexandria_va_dsm_2m.tif
  planning_resolution_m: 2.0
roi:
  polygon_lonlat_deg:
    - [-77.0537206, 38.8096679]
    - [-77.0514185, 38.8097083]
    - [-77.0514702, 38.8115095]
    - [-77.0537723, 38.8114691]
camera:
  preset: dji_phantom4_pro
survey:
  gsd_m: 0.025
  max_gsd_m: 0.0375
  agl_m: [40, 120]
  elevation_deg: [-90, -30]
optimizer: {seed: 1}
