# Elevation fusion (src/biro_elevation): barometer + DEM + GNSS altitude -> /biro/elevation.
elevation:
  ros__parameters:
    dem_dir: ""                  # folder of SRTM .hgt / GeoTIFF tiles; empty: no DEM
    publish_rate_hz: 10.0
