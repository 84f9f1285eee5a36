# Simulator options (common/sim/sim_options.h; units in the key names). Every key is optional.
sim:
  step_s: 0.2            # 5 Hz
  episode_steps: 50      # 10 s
  warmup_s: 120          # traffic builds up before the ego is inserted
  start_jitter_s: 60     # + seed-dependent extra warm-up
  min_route_m: 250
  ego: {length_m: 4.5, width_m: 1.8, max_speed_mps: 30, accel_min_mps2: -10, accel_max_mps2: 6,
        max_abs_curvature: 0.5, depart_speed_mps: 8}
  events: {offroad_tolerance_m: 0.3, stop_speed_mps: 0.5, stop_zone_m: 5,
           terminate_on_collision: true, terminate_on_offroad: true}
  reward: {progress: 1.0, progress_cap: 1.0, collision: 2.0, off_road: 1.0, red_light: 1.0, stop_line: 0.5, comfort: 0.2}
sumo:
  time_to_teleport_s: 120
  quiet: true
  read_radius_m: 250              # agents beyond this from the ego are not read (0 = all; same observations)
  sumo_collision_check: false     # SUMO's own collision check too (costs 20–26 % of a SUMO step, changes nothing)
  xml_validation: never           # SUMO schema checks of route/state files: never | local | auto (local: check a new scenario; costs 17 % of each episode start)
  # Extra cyclists / pedestrians for user scenarios (common/sim/README.md "Extra cyclists and
  # pedestrians"): s between departures over the whole net, 0 = off; pedestrians only on nets with
  # sidewalks/crossings. Generated once per (net, seed, periods) into extra_demand_dir.
  extra_bike_period_s: 0
  extra_ped_period_s: 0
  extra_car_period_s: 0           # s between extra car departures (randomTrips, vClass passenger), 0 = off
  extra_bus_period_s: 0           # s between extra bus departures (vClass bus), 0 = off
  # …or by density (randomTrips --insertion-density): departures per hour per km of lane the kind
  # may use, the same traffic per street on any network size; a kind takes a period or a density.
  extra_car_per_km_h: 0
  extra_bus_per_km_h: 0
  extra_bike_per_km_h: 0
  extra_ped_per_km_h: 0
  add_sidewalks: false            # netconvert guesses sidewalks/crossings for a net without them (cached)
  extra_demand_duration_s: 3600   # departures in [begin, begin + this)
  extra_demand_dir: ""            # "" → <state_cache_dir>/extra_demand or <tmp>/rdar_extra_demand
town:                    # rdar_scenarios --config configs/sim.yaml
  shapes: [grid, spider, rand]
  tls_fraction: 0.35
  allway_fraction: 0.2
  density: 1.0
  reference_road_m: 5400 # demand ∝ car-lane length / this (0: absolute rates)
  spider_demand: 0.7     # extra factor on spider towns (more road within 60 m)
  duration_s: 600
