# pi^D: options of rdar_drive_record / rdar_drive_train / rdar_drive_report and of
# deploy/train_driving.sh. Every key is optional; defaults and units are documented in
# common/driving/policy_model.h (model), trainer.h (train) and the tools' option structs.
sim:
  episode_steps: 250          # 50 s per recorded episode (the reset + warm-up dominates otherwise)
model:
  d_model: 48
  heads: 4
  mlp_hidden: 96
  self_blocks: 1
  head_hidden: 96
  choice: mode                # mode | sample
  actions:
    # m/s²: bins at the expert's hard brake (-6) and between, so emergency labels are not split
    # between -7 and -4.5 (SUMO's usual maximum), where the mode then under-braked
    accel_bins: [-7.0, -6.0, -5.0, -4.0, -3.0, -2.0, -1.2, -0.6, 0.0, 0.4, 0.8, 1.3, 1.9, 2.6]
train:
  epochs: 8
  label: expert               # the expert controller's action on every state (sim_options.h, ExpertOptions): one consistent driver
  batch_size: 64
  val_fraction: 0.1
  mask_prob: 0.4              # random agent masking
  mask_max_keep: 16
  brake_weight: 4.0           # loss weight of samples whose label accel < brake_below_mps2
  brake_below_mps2: -1.5
  mask_relabel: idm           # masked samples: label accel + IDM(visible) - IDM(all) (drive as if hidden agents were absent)
  threads: 2
  adam:
    lr: 0.001
record:
  beta: 0.3                   # DAgger: share of expert actions while pi^D drives
report:
  visible_k: 10
  dense_agents: 40
  episode_steps: 150          # 30 s evaluation episodes
