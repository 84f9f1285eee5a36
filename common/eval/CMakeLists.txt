# Closed-loop evaluation: relevance scorers (RDAR + baselines), a scripted π^D stand-in,
# the episode runner and metrics, the report (Table 1, Fig. 4, complexity) and scene pictures.
# No DDS and no process management in any of these targets but rdar_worker_pool.
rdar_library(rdar_eval_core SOURCES scorer.cc method_registry.cc scripted_policy.cc runner.cc metrics.cc
  DEPS rdar_model rdar_driving_api rdar_sim_core)
rdar_library(rdar_eval_report SOURCES report.cc scene_picture.cc DEPS rdar_eval_core rdar_plot rdar_test_scenes PkgConfig::CAIRO)


# The π^D factory of the `driving:` section (shared with the actor and evaluator services).
rdar_library(rdar_driving_factory SOURCES driving_factory.cc DEPS rdar_eval_core rdar_driving)

# The evaluation plan (options, job list, per-process executor) reads scenario-set files of the
# SUMO town generator, hence rdar_sim_sumo.
if(RDAR_WITH_SUMO)
  rdar_library(rdar_eval_plan SOURCES plan.cc DEPS rdar_eval_report rdar_sim_sumo rdar_driving_factory)
endif()
if(RDAR_WITH_SUMO)
  rdar_test(eval_test SOURCES eval_test.cc DEPS rdar_eval_plan TIMEOUT 900)
endif()

# The process pool of the rdar_eval command (fork, pipes, a line protocol); nothing of evaluation.
rdar_library(rdar_worker_pool SOURCES worker_pool.cc DEPS rdar_core)
rdar_test(worker_pool_test SOURCES worker_pool_test.cc DEPS rdar_worker_pool)
