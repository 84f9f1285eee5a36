# pi^D on real-city networks: what deploy/train_driving.sh records on the city nets of its mix
# (sections sim, sumo, record; rdar_drive_record --config). The towns keep configs/driving.yaml;
# this adds the traffic a bare OSM net lacks (common/sim/sumo_options.h: extra_* are seconds between
# departures over the whole network, randomTrips, deterministic per seed, cached). `sim` must
# describe the same scene as configs/driving.yaml's (the data files carry the scene hash).
sim:
  episode_steps: 250          # 50 s per recorded episode, as the towns
sumo:
  extra_car_period_s: 0.6     # s between extra car departures
  extra_bus_period_s: 20      # s between extra bus departures
  extra_bike_period_s: 3      # s between extra bicycle departures
  extra_ped_period_s: 1.5     # s between extra pedestrian departures
  add_sidewalks: true         # nets without sidewalks get netconvert's guessed ones (cached)
  extra_demand_duration_s: 1200
