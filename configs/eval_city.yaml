# rdar_eval over the real-city networks at hand (issue "Real cities"): Table 1 and the metrics
# against k for every method of configs/eval.yaml, including the committed RDAR scorers, on real
# geometry with added traffic. Keys as in configs/eval.yaml, which documents each.
#   deploy/evaluate.sh runs/eval_city      with RDAR_EVAL_CONFIG=configs/eval_city.yaml (resumable)
eval:
  out_dir: runs/eval_city       # run folder: episodes.jsonl (one JSON line per episode) and report/
  workers: 2                    # worker processes, one SUMO each (libsumo: one simulation per process)
  # The real networks at hand (paths relative to the working directory, the repository): the
  # sumo-tools DRT OSM net (Debian package sumo-tools; bare, so the extra demand below gives it its
  # traffic) and the real-city scenarios of ../shared/scenarios (their own demand plus the extra).
  # A clone without ../shared: drop those lines, or pass --scenario FILE (repeatable).
  scenarios:
    - /usr/share/sumo/tools/game/DRT/osm.net.xml
    - ../shared/scenarios/ingolstadt7/ingolstadt7.sumocfg
    - ../shared/scenarios/bologna_acosta/acosta.sumocfg
    - ../shared/scenarios/monaco/monaco.sumocfg
  seeds_per_scenario: 125       # 4 × 125 = 500 pairs: ≥ 500 episodes per method
  seed_base: 1000
  max_episodes: -1              # first n scenario seeds only (-1: all)
  episode_steps: -1             # override of sim.episode_steps (-1: keep; 50 steps = 10 s)
  ks: [1, 2, 4, 6, 8, 10, 15, 20]   # agents shown to π^D (no_filter runs once, k = all)
  table_k: 10                   # k of Table 1
  curve_episodes: 60            # other ks only on the first n scenario seeds (-1: all): 15 per network
  action: mode                  # π^D action: mode (greedy) | sample
  retries: 1                    # re-runs of a job whose worker process died (SUMO aborts)
  state_cache: true             # SUMO warm-start states in <out_dir>/state_cache (sumo.state_cache_dir overrides)
  complexity_ns: [8, 16, 32, 64, 96, 128]   # N of the complexity plot (synthetic scenes)
  complexity_reps: 5            # timed repetitions per (method, N); the median is kept
  pictures:                     # one episode drawn frame by frame into report/pictures/
    method: ""                  # "" = the first method that filters (not no_filter)
    k: 10
    episode: 0                  # index into the scenario seeds
    frames: 25
    every: 1                    # every n-th step
driving:                        # π^D
  kind: model                   # model (frozen π^D file) | scripted (rule-based IDM stand-in)
  model_file: models/pi_d.bin   # relative to this file: the committed default (deploy/train_driving.sh)
  flops_per_scene: -1           # π^D FLOPs per scene for attribution's FLOP count (-1: policy estimate)
  scripted: {sigma_mps2: 0.6, time_headway_s: 1.2, corridor_half_width_m: 1.6, horizon_m: 60}
methods:                        # one entry per method; `name` defaults to rdar_<arch> or the kind
  # RDAR: the architecture of the trained weights (configs/train.yaml's and quick.yaml's rdar.model) and a weight
  # file (snapshot or params file) or a run's weights folder (its newest snapshot is taken).
  # The committed models (configs/models/README.md; paths relative to the working directory). To evaluate a run of
  # your own instead, point weights at its folder, e.g. runs/train/weights (the newest snapshot).
  - {kind: rdar, name: rdar_full_scene, model: {arch: full_scene, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: configs/models/rdar_full_scene_1224b.bin}
  # The paper's method in its other two architectures, at k = 10 only (curves: false).
  - {kind: rdar, name: rdar_agent_encoder, curves: false, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: configs/models/rdar_agent_encoder.bin}
  - {kind: rdar, name: rdar_agent_features, curves: false, model: {arch: agent_features, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: configs/models/rdar_agent_features.bin}
  # Extensions, not the paper's method (distillation from the path scorer; their own rows), at k = 10
  # only (curves: false): 4 × 500 jobs instead of 4 × 920 (~30 min less per run).
  - {kind: rdar, name: ext_distill_rl_full_scene, curves: false, model: {arch: full_scene, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: configs/models/rdar_full_scene_distill_rl.bin}
  - {kind: rdar, name: ext_distill_full_scene, curves: false, model: {arch: full_scene, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: configs/models/rdar_full_scene_distill.bin}
  - {kind: rdar, name: ext_distill_agent_encoder, curves: false, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: configs/models/rdar_agent_encoder_distill.bin}
  - {kind: rdar, name: ext_distill_agent_features, curves: false, model: {arch: agent_features, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: configs/models/rdar_agent_features_distill.bin}
  - {kind: closest}
  - {kind: random, seed: 7}
  - {kind: attribution, attribution_batch: 256}
  - {kind: path}                # rule-based route-aware ranking: a ceiling baseline, not a learned method
  - {kind: no_filter}
# sim:, scene:, sumo:, fake: sections as in configs/sim.yaml (common/sim/sim_options.h).
sim:
  backend: sumo                 # sumo | fake
  step_s: 0.2
  episode_steps: 50
  warmup_s: 120                 # the first start time of a scenario's traffic…
  start_jitter_s: 300           # …plus a seed's offset in [0, 300 s): seeds differ by start time and ego route
sumo:
  time_to_teleport_s: 120
  # City traffic of every kind on top of each scenario's own (common/sim/sumo_options.h), by
  # density: departures per hour per km of the lanes the kind may use (randomTrips
  # --insertion-density), so every network gets the same traffic per street whatever its size;
  # generated once per traffic chain, deterministic, cached. Measured with no filter on 6 seeds per
  # network (common/sim/README.md "City demand by density"): 20–96 agents within 60 m of the ego,
  # mean 44 (DRT OSM), 56 (ingolstadt7), 70 (bologna_acosta), 56 (monaco).
  extra_car_per_km_h: 200
  extra_bus_per_km_h: 6
  extra_bike_per_km_h: 60
  extra_ped_per_km_h: 150
  add_sidewalks: true           # nets without sidewalks get netconvert's guessed ones (cached)
  quiet: true
  warmup_checkpoint_s: 10       # one shared warm-up per scenario (common/sim/sumo_simulator.h): a seed's
  warmup_chains: 4              # warm-up costs ≤ 10 s of simulation instead of 120–420 s; 4 traffic realisations per network
