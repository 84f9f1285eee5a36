# RDAR learning core: sampling, V-trace, loss, unrolls; model and learner on rdar_nn.
# No DDS in any of these targets.
rdar_library(rdar_rl SOURCES rl_options.cc sampling.cc vtrace.cc loss.cc unroll.cc
  DEPS rdar_core rdar_scene Eigen3::Eigen)
rdar_test(rdar_sampling_test SOURCES sampling_test.cc DEPS rdar_rl)
rdar_test(rdar_vtrace_test SOURCES vtrace_test.cc DEPS rdar_rl)
rdar_test(rdar_loss_test SOURCES loss_test.cc DEPS rdar_rl)
rdar_test(rdar_unroll_test SOURCES unroll_test.cc DEPS rdar_rl)

rdar_library(rdar_model SOURCES model.cc DEPS rdar_rl rdar_nn)
rdar_library(rdar_learner SOURCES learner.cc DEPS rdar_model rdar_rl rdar_nn)
rdar_test(rdar_model_test SOURCES model_test.cc DEPS rdar_learner TIMEOUT 300)
rdar_test(rdar_learning_test SOURCES learning_test.cc DEPS rdar_learner TIMEOUT 300)
rdar_test(rdar_rl_options_test SOURCES rl_options_test.cc DEPS rdar_model)
rdar_test(rdar_learner_checkpoint_test SOURCES learner_checkpoint_test.cc DEPS rdar_learner)
# Warm start by distillation from a teacher ranking (rdar_distill; an extension, not the paper's method).
rdar_library(rdar_rl_distill SOURCES distill.cc DEPS rdar_model rdar_nn)
rdar_test(rdar_distill_test SOURCES distill_test.cc DEPS rdar_rl_distill rdar_test_scenes TIMEOUT 300)
