# π^D's closed-loop check on held-out real cities (issue "Real cities", common/driving/README.md):
#   build/bin/rdar_drive_report --config configs/drive_report_city.yaml \
#     --sets configs/drive_report_city_sets.yaml --model configs/models/pi_d.bin --out OUT
# 30 s episodes after a 120–420 s warm-up; the bare DRT net gets a car every second (ingolstadt7
# keeps its own demand plus the same cars). ~6 min on 2 cores once the warm-up states are cached.
sim:
  step_s: 0.2
  episode_steps: 150
  warmup_s: 120
  start_jitter_s: 300
sumo:
  time_to_teleport_s: 120
  quiet: true
  extra_car_period_s: 1.0
  warmup_checkpoint_s: 10
  warmup_chains: 1
  state_cache_dir: runs/drive_report_city/state_cache   # warm-up states (content-keyed), relative to the working directory
report:
  visible_k: 10
  dense_agents: 40
  episode_steps: 150
