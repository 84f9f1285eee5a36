# A longer RDAR training run: quick.yaml's learner and model on 8 generated
# training towns, with the evaluation's warm-up (120 s + [0, 300 s) of traffic before the ego
# starts) and warm-up checkpoints. No evaluator process: both cores go to the actors and the
# learner; evaluate afterwards with deploy/evaluate.sh (rdar_eval, configs/eval.yaml).
#   deploy/train_rdar.sh 3600        # = RDAR_CONFIG=configs/train.yaml deploy/run.sh for 3600 s
experiment:
  domain_id: 62
  topic_prefix: train
  run_dir: runs/train        # weights/ (the param server's snapshots), learner/ checkpoints, logs, results
  # DDS Security (README "DDS Security and hostile participants"): certificates, signed governance and
  # permissions per role, encryption. Keystore: deploy/rdar keystore CONFIG (or made by deploy/rdar start).
  security: {enabled: false}   # keystore: "" (= <run_dir>/keystore)
scene:
  max_agents: 128
  agent_radius_m: 60
rdar:
  unroll_length: 16
  sampling: {k_min: 2, k_max: 12}
  model: {arch: full_scene, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32, init_seed: 1}
learner:
  batch_size: 8
  learning_rate: 3.0e-4
  threads: 1
  publish_every: 2
  checkpoint_every: 20
  # entropy_weight 0.004, not the paper's 0.2: our reward is per episode (docs/path_scorer_2026-12-15: 30 % vs 79 % collisions)
  loss: {critic_weight: 0.1, entropy_weight: 0.004, smooth_weight: 0.05, discount: 0.99}
  # Sample reuse, an extension (common/rl/rl_options.h): replay updates per fresh update, run
  # in the learner's idle time on the last replay_buffer_unrolls trained unrolls. 0 = the
  # paper's single pass. REPLAY_RATIO=r deploy/train_rdar.sh … trains with it in its own folder.
  replay_ratio: 0
  # Return normalisation, an extension (PopArt: the critic in units of the v-targets' running mean
  # and sd, common/rl/rl_options.h). false = the paper's critic.
  return_norm: false
actor:
  scenario_set: train
  max_workers: 2
  driving_action: mode
  # Extension (a), not the paper's method: each reward minus this × JS(π^D on the filtered scene ‖
  # π^D on the full scene), reward per nat (DIVERGENCE_SHAPING=w deploy/train_rdar.sh). 0 = off.
  divergence_shaping: 0
sim_worker:
  scenarios: runs/train/scenarios/sets.yaml
  # Up to 4 training episodes after each start from a seed go on in the traffic the previous one
  # left, with a new ego (no state load: system_bench 1x2 0.60 -> 0.79 of bare SUMO; eval
  # episodes always start from their seed). 0: every episode from its seed.
  continue_episodes: 4
# Every SUMO of this config (common/sim/sumo_simulator.h): one shared warm-up per town in 8 traffic
# chains, episodes start on the chains' checkpoints (a new seed costs no warm-up), agents beyond
# 250 m of the ego are not read (same observations, fewer libsumo calls).
sumo: {warmup_checkpoint_s: 10, warmup_chains: 8, start_on_checkpoints: true, read_radius_m: 250}
sim:
  backend: sumo
  episode_steps: 50          # 10 s at 5 Hz
  warmup_s: 120
  start_jitter_s: 300
driving:
  kind: model
  model_file: models/pi_d.bin
monitor:
  refresh_s: 10
  stale_after_s: 30
deploy:
  actors: 1
  workers_per_actor: 2
  evaluators: 0
