# Elevation node (src/biro_elevation/node.py): barometer + DEM + GNSS altitude -> /biro/elevation.
# Every parameter is declared with this description and range; a value outside the range stops the
# node with a message naming it (exit 2). Floats must be written with a decimal point.
# Defaults = biro_elevation.fusion.FusionConfig; the figures they give are in docs/elevation.md.
elevation:
  ros__parameters:
    # --- inputs and outputs
    dem_dir: ""                      # folder of SRTM .hgt/.hgt.zip (1" or 3") and GeoTIFF tiles; "" = no DEM.
                                     # A missing folder or tile is a WARN on /diagnostics, never a crash.
    profile_gpx: ""                  # an outside elevation profile (route planner GPX with <ele>), matched to
                                     # each accepted fix along distance; "" = none; unreadable = WARN
    dem_cache_mb: 256                # LRU tile cache bound, MiB (3" tile 5.8 MiB, 1" tile 50 MiB)
    publish_rate_hz: 10.0            # least /biro/elevation rate; it is also published per fused baro sample
    diagnostics_period_s: 1.0        # /diagnostics period, s
    frame_id: "base_link"            # header.frame_id of /biro/elevation
    queue_depth: 100                 # reliable QoS depth of subscriptions and the publisher
    # --- sensor timeouts (bus time, s): after them the source is reported lost on /diagnostics
    baro_timeout_s: 1.0              # /biro/pressure (10 Hz)
    fix_timeout_s: 3.0               # /biro/fix (1 Hz): "no GNSS fix" (garage) -> barometer-only slope
    motor_timeout_s: 0.5             # /biro/motor (50 Hz): distance frozen, slope held
    source_window_s: 3.0             # a source is in ElevationEstimate.sources if fused this recently
    # --- noise models (1 sigma)
    sigma_baro_m: 0.01               # one baro altitude sample, m (BME280 0.2 Pa RMS = 1.7 cm; tuned 1 cm
                                     # so that slope_std is calibrated on the virtual drive)
    baro_drift_m_per_sqrt_s: 0.006   # random walk of the baro offset (weather drift), m/sqrt(s)
    standstill_baro_m_per_sqrt_s: 0.05  # extra offset random walk while standing (doors, HVAC), m/sqrt(s)
    slope_change_per_sqrt_m: 0.003   # random walk of the slope per sqrt(m) travelled
    alt_jitter_m_per_sqrt_m: 0.0     # extra altitude random walk per sqrt(m) travelled
    sigma_dem_m: 1.5                 # DEM post on the road (SRTM on roads 1-3 m)
    dem_pos_sigma_per_pdop_m: 1.0    # horizontal GNSS error per unit pDOP; x terrain gradient -> DEM noise, m
    dem_gradient_step_m: 15.0        # finite-difference step for that gradient, m
    gnss_base_m: 2.5                 # GNSS altitude per unit pDOP, m (pDOP 2 -> 5 m)
    gnss_max_pdop: 7.0               # GNSS altitude rejected above (paper 3.1.2: <=4 good, 5-7 acceptable, >7 poor)
    sigma_profile_m: 1.5             # outside (route planner) elevation profile, m
    profile_every_m: 10.0            # an unchanged profile value is fused again after this distance, m
    sigma_accel_slope: 0.03          # one accelerometer slope sample (10 Hz; pitch, vibration); ride files
                                     # with accel_long_mps2 only, the node has no accelerometer topic yet
    accel_window_s: 2.0              # accelerometer and wheel speed smoothed alike (local fit) over this, s
    accel_min_speed_mps: 1.0         # accelerometer slope used only above this speed (braking pitch), m/s
    # --- gates and robustness
    gate_sigma: 4.0                  # innovation gate, standard deviations
    baro_gate_floor_m: 2.0           # baro refused by the gate only beyond this innovation, m (spikes are
                                     # caught before: > 150 Pa/s + 5 Pa)
    gnss_reanchor_after_s: 60.0      # GNSS (errors last minutes) may re-anchor the state only this long after
                                     # the last accepted DEM/profile sample, s
    gate_reset: 20                   # consecutive refusals after which a source is believed again (re-anchor)
    frozen_baro_s: 3.0               # identical pressure readings this long = frozen sensor, s
    track_margin_m: 25.0             # a fix farther than 1.3 x wheel distance + this from the last = a jump, m
    # --- state priors and motion
    init_slope_std: 0.08             # prior slope 1 sigma; re-applied when driving off after a stop
    init_alt_std_m: 100.0            # prior altitude / baro offset 1 sigma, m
    standstill_mps: 0.05             # below: standstill (distance does not advance, slope frozen), m/s
    stop_reopen_s: 5.0               # stop length after which the slope is re-opened (U-turn), s
    max_dt_s: 2.0                    # longest time gap that advances distance by speed x time, s
