# The driving policy π^D: the seam (driving_policy.h) and its implementations.
rdar_library(rdar_driving_api SOURCES driving_policy.cc DEPS rdar_scene)
rdar_test(driving_policy_test SOURCES driving_policy_test.cc DEPS rdar_driving_api)

# The learned π^D: model + frozen file, behaviour-cloning data, trainer, closed-loop rollouts.
rdar_library(rdar_driving
  SOURCES model_options.cc interaction_features.cc policy_model.cc policy_file.cc dataset.cc trainer.cc rollout.cc
  DEPS rdar_driving_api rdar_nn rdar_sim_core rdar_plot)
rdar_test(driving_model_test SOURCES driving_model_test.cc DEPS rdar_driving TIMEOUT 120)
rdar_test(driving_data_test SOURCES driving_data_test.cc DEPS rdar_driving TIMEOUT 120)
rdar_test(driving_train_test SOURCES driving_train_test.cc DEPS rdar_driving TIMEOUT 300)

add_subdirectory(tools)
