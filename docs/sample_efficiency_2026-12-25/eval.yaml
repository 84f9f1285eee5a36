# rdar_eval (services/tools/rdar_eval.cc, common/eval/plan.h): closed-loop evaluation of relevance
# methods × k × evaluation scenario seeds. Every key is optional except the scenarios. Units in names.
#   rdar_eval --config configs/eval.yaml --out runs/eval_<date>          (resumes when re-run)
#   rdar_eval --config configs/eval.yaml --scenario <any.sumocfg> --seeds 50 --out runs/city
eval:
  out_dir: runs/eval_cmp            # run folder: episodes.jsonl (one JSON line per episode) and report/
  workers: 2                    # worker processes, one SUMO each (libsumo: one simulation per process)
  scenario_sets: runs/train/scenarios/sets.yaml  # rdar_scenarios output (deploy/train_rdar.sh): its `eval` list; paths relative to the working directory…
  # scenarios: [../shared/scenarios/ingolstadt7/ingolstadt7.sumocfg]  # …or explicit scenarios
  # seeds_per_scenario: 5       #    with episode seeds seed_base, seed_base + 1, …
  # seed_base: 1000
  max_episodes: 600             # the first 600 seeds of configs/eval.yaml (30 per town; ~580 valid pairs)
                                # (~4 % of seeds cannot insert the ego in these dense towns, a sim_error in every method: ≥ 2000 pairs remain)
  episode_steps: -1             # override of sim.episode_steps (-1: keep; 50 steps = 10 s)
  ks: [10]   # agents shown to π^D (no_filter runs once, k = all)
  table_k: 10                   # k of Table 1
  curve_episodes: -1            # other ks only on the first n scenario seeds (-1: all); Fig. 4 uses those n (≥ 200 valid: ~4 % cannot insert the ego)
  table_first: true             # Table 1's jobs of every seed before the other ks (a run cut short has Table 1 on its finished pairs)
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
  model_file: ../../configs/models/pi_d.bin   # relative to this file: the committed default (deploy/train_driving.sh)
  flops_per_scene: -1           # π^D FLOPs per scene for attribution's FLOP count (-1: policy estimate)
  scripted: {sigma_mps2: 0.6, time_headway_s: 1.2, corridor_half_width_m: 1.6, horizon_m: 60}
methods:
  # 18-min agent-encoder scorers, each trained alone on this machine from a fresh scorer
  # (docs/sample_efficiency_2026-12-25/README.md); the first 600 seeds of configs/eval.yaml.
  - {kind: rdar, name: ae18_single_pass, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: runs/cmp_faithful_ae/weights}
  - {kind: rdar, name: ae18_single_pass_b, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: runs/cmp_faithful2_ae/weights}
  - {kind: rdar, name: ae18_single_pass_c, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: runs/cmp_faithful3_ae/weights}
  - {kind: rdar, name: ae18_ext_replay2, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: runs/cmp_replay2_ae/weights}
  - {kind: rdar, name: ae18_ext_shaping05, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: runs/cmp_shaping05_ae/weights}
  - {kind: rdar, name: ae18_ext_return_norm, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: runs/cmp_retnorm_ae/weights}
  - {kind: rdar, name: ae18_ext_batch16, model: {arch: agent_encoder, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32}, weights: runs/cmp_batch16_ae/weights}
  - {kind: closest}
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
  quiet: true
  warmup_checkpoint_s: 10       # one shared warm-up per scenario (common/sim/sumo_simulator.h): a seed's
  warmup_chains: 1              # warm-up costs ≤ 10 s of simulation instead of 120–420 s
