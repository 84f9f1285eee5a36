# The main job's experiment (README, deploy/run.sh): a short local training run on generated towns.
# Every key is optional (defaults in the options structs; units in the names or comments).
experiment:
  domain_id: 61              # DDS domain of this experiment (0..232)
  topic_prefix: quick        # topics are rdar/quick/*: two experiments never mix
  run_dir: runs/quick        # logs, checkpoints, results (relative to the repository)
  # DDS Security (README "DDS Security and hostile participants"): certificates, signed governance and
  # permissions per role, encryption. Keystore: deploy/rdar keystore CONFIG (or made by deploy/rdar start).
  security: {enabled: false}   # keystore: "" (= <run_dir>/keystore)

scene:
  max_agents: 128            # N_max agent slots
  agent_radius_m: 60

rdar:
  unroll_length: 16          # steps per Trajectory
  sampling: {k_min: 2, k_max: 12}
  model: {arch: full_scene, d_model: 32, heads: 4, mlp_hidden: 64, latent_tokens: 8, head_hidden: 32, init_seed: 1}

learner:
  batch_size: 8              # unrolls per update
  learning_rate: 3.0e-4      # higher than the paper's 2e-5: minutes, not days, of training
  threads: 1
  publish_every: 2           # updates between snapshots to the param server
  checkpoint_every: 20
  # entropy_weight 0.004, not the paper's 0.2: our reward is per episode (docs/path_scorer_2026-12-15: 30 % vs 79 % collisions)
  loss: {critic_weight: 0.1, entropy_weight: 0.004, smooth_weight: 0.05, discount: 0.99}

actor:
  scenario_set: train
  max_workers: 2
  driving_action: mode

sim_worker:
  scenarios: runs/quick/scenarios/sets.yaml
  # Up to 4 training episodes after each start from a seed go on in the traffic the previous one
  # left, with a new ego (no state load: system_bench 1x2 0.60 -> 0.79 of bare SUMO; eval
  # episodes always start from their seed). 0: every episode from its seed.
  continue_episodes: 4

sim:
  backend: sumo              # every simulator of this config (sim_workers, evaluator): sumo | fake
  episode_steps: 50          # 10 s at 5 Hz
  warmup_s: 60
  start_jitter_s: 30

driving:
  kind: model                # the frozen π^D; `kind: scripted` = the rule-based stand-in
  model_file: models/pi_d.bin  # relative to this file; reproduced by deploy/train_driving.sh (common/driving/README.md)

# Every SUMO of this config (common/sim/sumo_simulator.h): one shared warm-up per town in 8 traffic
# chains, episodes start on the chains' checkpoints (a new seed costs no warm-up), agents beyond
# 250 m of the ego are not read (same observations, fewer libsumo calls).
sumo: {warmup_checkpoint_s: 10, warmup_chains: 8, start_on_checkpoints: true, read_radius_m: 250}

evaluator:
  scenario_sets: runs/quick/scenarios/sets.yaml
  episodes: 4                # evaluation (town, seed) pairs per weight version
  k: [4, 10]
  finish_set: true           # complete reports: a version finishes the list before the next is taken

monitor:
  refresh_s: 2
  stale_after_s: 6

deploy:
  actors: 1
  workers_per_actor: 2
  evaluators: 1
